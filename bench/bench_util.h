// Benchmark helpers: median-of-N wall-clock timing and one-JSON-object-per-line records.
// Every record is printed to stdout as soon as it is measured, so a partial run is still useful.
#pragma once

#include <torch/cuda.h>
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "model/core/dtype_name.h"

namespace mambabev::bench {

struct BenchContext {
  int threads = 0;      // intra-op threads in use
  int repeats = 5;      // timed runs per measurement (after one warm-up)
  bool quick = true;    // the default suite; false adds the slow measurements (base preset, L=40000)
  std::vector<int64_t> batch_sizes = {1};
  std::vector<std::string> presets = {"small", "tiny"};
  torch::Device device = torch::kCPU;      // where the suites run
  torch::ScalarType dtype = torch::kFloat;  // the networks' weights and activations

  // Waits for the device's queued work (CUDA kernels run asynchronously); no-op on CPU.
  void Synchronize() const {
    if (device.is_cuda()) torch::cuda::synchronize(device.index());
  }
  // The dtype as the records name it.
  std::string dtype_name() const { return DtypeName(dtype); }
};

// Runs fn once to warm up, then `repeats` times; returns the median in milliseconds.
inline double MedianMs(const std::function<void()>& fn, int repeats) {
  fn();
  std::vector<double> ms;
  for (int i = 0; i < std::max(1, repeats); ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    fn();
    const auto t1 = std::chrono::steady_clock::now();
    ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
  }
  std::sort(ms.begin(), ms.end());
  return ms[ms.size() / 2];
}

// MedianMs of fn up to the end of the work it queued on ctx.device.
inline double DeviceMedianMs(const BenchContext& ctx, const std::function<void()>& fn, int repeats) {
  return MedianMs(
      [&] {
        fn();
        ctx.Synchronize();
      },
      repeats);
}

// One JSON record: {"bench": name, field: value, ...}. Values are numbers or strings.
class Record {
 public:
  explicit Record(const std::string& bench) { Add("bench", bench); }
  Record& Add(const std::string& key, const std::string& value) {
    fields_.push_back("\"" + key + "\": \"" + value + "\"");
    return *this;
  }
  Record& Add(const std::string& key, const char* value) { return Add(key, std::string(value)); }
  Record& Add(const std::string& key, double value) {
    std::ostringstream s;
    s.precision(6);
    s << value;
    fields_.push_back("\"" + key + "\": " + s.str());
    return *this;
  }
  Record& Add(const std::string& key, int64_t value) {
    fields_.push_back("\"" + key + "\": " + std::to_string(value));
    return *this;
  }
  Record& Add(const std::string& key, int value) { return Add(key, static_cast<int64_t>(value)); }
  void Print() const {
    std::string line = "{";
    for (size_t i = 0; i < fields_.size(); ++i) line += (i ? ", " : "") + fields_[i];
    line += "}";
    std::printf("%s\n", line.c_str());
    std::fflush(stdout);
  }

 private:
  std::vector<std::string> fields_;
};

}  // namespace mambabev::bench
