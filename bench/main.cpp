// mambabev-bench: prints one JSON record per line.
//   mambabev-bench                      quick suite (a few minutes on 2 cores)
//   --full                              adds base preset and L = 40000
//   --suite=mamba2|backbone|forward     run one suite (repeatable)
//   --presets=small,tiny,base  --batch_sizes=1,2  --threads=N  --repeats=N
//   --device=cpu|cuda|cuda:N  --dtype=float32|float16|bfloat16 (float16: CUDA only)
#include <ATen/Parallel.h>
#include <torch/cuda.h>

#include <cstdlib>
#include <iostream>
#include <set>
#include <string>
#include <thread>

#include "bench/suites.h"
#include "model/core/allocator.h"

namespace {

std::vector<std::string> SplitCsv(const std::string& s) {
  std::vector<std::string> out;
  size_t start = 0;
  while (start <= s.size()) {
    const size_t comma = s.find(',', start);
    const std::string item = s.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    if (!item.empty()) out.push_back(item);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

constexpr const char* kUsage =
    "usage: mambabev-bench [--full] [--suite=mamba2|backbone|forward]... "
    "[--presets=a,b] [--batch_sizes=1,2] [--threads=N] [--repeats=N]\n"
    "                      [--device=cpu|cuda|cuda:N] [--dtype=float32|float16|bfloat16]\n";

torch::ScalarType ParseDtype(const std::string& name) {
  if (name == "float32") return torch::kFloat;
  if (name == "float16") return torch::kHalf;
  if (name == "bfloat16") return torch::kBFloat16;
  throw std::invalid_argument(name);
}

[[noreturn]] void Usage(const std::string& bad) {
  std::cerr << "mambabev-bench: unknown or malformed argument '" << bad << "'\n"
            << kUsage;
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  using namespace mambabev::bench;
  mambabev::KeepLargeAllocationsInHeap();  // as the server does
  BenchContext ctx;
  ctx.threads = static_cast<int>(std::thread::hardware_concurrency());
  std::set<std::string> suites;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&](const std::string& key) -> const char* {
      return arg.rfind(key + "=", 0) == 0 ? argv[i] + key.size() + 1 : nullptr;
    };
    try {
      if (arg == "--help") {
        std::cout << kUsage;
        return 0;
      }
      if (arg == "--full") {
        ctx.quick = false;
        ctx.presets = {"small", "tiny", "base"};
        ctx.batch_sizes = {1, 2};
      } else if (const char* v = value("--suite")) {
        if (std::string(v) != "mamba2" && std::string(v) != "backbone" && std::string(v) != "forward") Usage(arg);
        suites.insert(v);
      } else if (const char* v = value("--presets")) {
        ctx.presets = SplitCsv(v);
      } else if (const char* v = value("--batch_sizes")) {
        ctx.batch_sizes.clear();
        for (const auto& b : SplitCsv(v)) ctx.batch_sizes.push_back(std::stoll(b));
      } else if (const char* v = value("--threads")) {
        ctx.threads = std::stoi(v);
      } else if (const char* v = value("--repeats")) {
        ctx.repeats = std::stoi(v);
      } else if (const char* v = value("--device")) {
        ctx.device = torch::Device(v);
      } else if (const char* v = value("--dtype")) {
        ctx.dtype = ParseDtype(v);
      } else {
        Usage(arg);
      }
    } catch (const std::exception&) {  // std::stoi's and torch::Device's parse errors
      Usage(arg);
    }
  }
  if (ctx.threads <= 0 || ctx.repeats <= 0) Usage("--threads/--repeats must be positive");
  if (ctx.device.is_cuda() && !torch::cuda::is_available()) {
    std::cerr << "mambabev-bench: --device=" << ctx.device
              << " but this LibTorch sees no CUDA device\n";
    return 2;
  }
  if (!ctx.device.is_cpu() && !ctx.device.is_cuda()) Usage("--device must be cpu or cuda[:N]");
  if (ctx.dtype == torch::kHalf && !ctx.device.is_cuda()) {
    std::cerr << "mambabev-bench: --dtype=float16 needs --device=cuda (this CPU LibTorch has no "
                 "float16 kernels; use bfloat16)\n";
    return 2;
  }
  at::set_num_threads(ctx.threads);
  Record("config").Add("threads", ctx.threads).Add("repeats", ctx.repeats)
      .Add("quick", ctx.quick ? "yes" : "no").Add("device", ctx.device.str())
      .Add("dtype", ctx.dtype_name()).Print();
  if (suites.empty()) suites = {"mamba2", "backbone", "forward"};
  if (suites.count("mamba2")) RunMamba2Suite(ctx);
  if (suites.count("backbone")) RunBackboneSuite(ctx);
  if (suites.count("forward")) RunForwardSuite(ctx);
  return 0;
}
