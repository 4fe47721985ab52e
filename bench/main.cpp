// mambabev-bench: prints one JSON record per line.
//   mambabev-bench                      quick suite (a few minutes on 2 cores)
//   --full                              adds base preset and L = 40000
//   --suite=mamba2,backbone,forward     the suites to run (default: all three)
//   --presets=small,tiny,base  --batch_sizes=1,2  --threads=N  --repeats=N
//   --device=cpu|cuda|cuda:N  --dtype=float32|float16|bfloat16 (float16: CUDA only)
//
// The command line has a parser of its own rather than base/command_line.h's: this binary is
// built on GPU machines that have only PyTorch's LibTorch (MAMBABEV_MODEL_ONLY, top
// CMakeLists.txt), where Abseil may not exist. It keeps base/command_line.h's rules and shapes:
// --name=value (plain --name for --full), a flag given twice, an unknown flag, a value that does
// not parse and a positional argument are refused with "mambabev-bench: <message>", the usage and
// exit code 2; --help prints "usage:", the usage and "flags:" with one line per flag.
#include <ATen/Parallel.h>
#include <torch/cuda.h>

#include <algorithm>
#include <functional>
#include <iostream>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "bench/suites.h"
#include "model/core/allocator.h"
#include "model/core/dtype_name.h"

namespace {

using mambabev::bench::BenchContext;

constexpr int kExitUsageError = 2;

constexpr char kUsage[] =
    "  mambabev-bench [--full] [--suite=mamba2,backbone,forward] [--presets=a,b]\n"
    "                 [--batch_sizes=1,2] [--threads=N] [--repeats=N]\n"
    "                 [--device=cpu|cuda|cuda:N] [--dtype=float32|float16|bfloat16]\n"
    "    Prints one JSON record per measurement (bench/suites.h).\n";

std::vector<std::string> SplitCsv(const std::string& s) {
  std::vector<std::string> out;
  size_t start = 0;
  while (start <= s.size()) {
    const size_t comma = s.find(',', start);
    const std::string item =
        s.substr(start, comma == std::string::npos ? std::string::npos : comma - start);
    if (!item.empty()) out.push_back(item);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

// A positive integer, all of `text`.
std::optional<int64_t> ParsePositive(const std::string& text) {
  size_t end = 0;
  int64_t value = 0;
  try {
    value = std::stoll(text, &end);
  } catch (const std::exception&) {  // not a number, or out of range
    return std::nullopt;
  }
  if (end != text.size() || value <= 0) return std::nullopt;
  return value;
}

// One flag: its name, help and default as --help lists them, what a value looks like (for the
// error of one that does not parse), and the setter (false: the value does not parse).
struct Flag {
  const char* name;
  const char* help;
  std::string default_value;
  const char* expected;  // "true or false": a bool flag, which also takes plain --name
  std::function<bool(const std::string&)> set;

  bool is_bool() const { return expected == kBoolValue; }
  static constexpr const char* kBoolValue = "true or false";
};

std::vector<Flag> Flags(BenchContext& ctx, std::set<std::string>& suites) {
  return {
      {"full", "adds the base preset, batch 2 and L = 40000", "false", Flag::kBoolValue,
       [&](const std::string& v) {
         if (v == "true") {
           ctx.quick = false;
           ctx.presets = {"small", "tiny", "base"};
           ctx.batch_sizes = {1, 2};
         }
         return v == "true" || v == "false";
       }},
      {"suite", "the suites to run, comma-separated: mamba2, backbone, forward",
       "mamba2,backbone,forward", "mamba2, backbone or forward, comma-separated",
       [&](const std::string& v) {
         for (const std::string& s : SplitCsv(v)) {
           if (s != "mamba2" && s != "backbone" && s != "forward") return false;
           suites.insert(s);
         }
         return !suites.empty();
       }},
      {"presets", "the forward suite's presets, comma-separated", "small,tiny", "preset names",
       [&](const std::string& v) {
         ctx.presets = SplitCsv(v);
         return !ctx.presets.empty();
       }},
      {"batch_sizes", "the forward suite's batch sizes, comma-separated", "1",
       "positive integers, comma-separated",
       [&](const std::string& v) {
         ctx.batch_sizes.clear();
         for (const std::string& b : SplitCsv(v)) {
           const std::optional<int64_t> n = ParsePositive(b);
           if (!n) return false;
           ctx.batch_sizes.push_back(*n);
         }
         return !ctx.batch_sizes.empty();
       }},
      {"threads", "LibTorch intra-op threads", std::to_string(ctx.threads), "a positive integer",
       [&](const std::string& v) {
         const std::optional<int64_t> n = ParsePositive(v);
         if (n) ctx.threads = static_cast<int>(*n);
         return n.has_value();
       }},
      {"repeats", "timed runs per measurement (the median is reported)",
       std::to_string(ctx.repeats), "a positive integer",
       [&](const std::string& v) {
         const std::optional<int64_t> n = ParsePositive(v);
         if (n) ctx.repeats = static_cast<int>(*n);
         return n.has_value();
       }},
      {"device", "where the suites run: cpu, cuda or cuda:N", ctx.device.str(),
       "cpu, cuda or cuda:N",
       [&](const std::string& v) {
         try {
           ctx.device = torch::Device(v);
         } catch (const std::exception&) {  // torch::Device's parse error
           return false;
         }
         return ctx.device.is_cpu() || ctx.device.is_cuda();
       }},
      {"dtype", "the networks' weights and activations (float16: CUDA only)",
       mambabev::DtypeName(ctx.dtype), mambabev::DtypeNames(),
       [&](const std::string& v) {
         const std::optional<c10::ScalarType> dtype = mambabev::DtypeFromName(v);
         if (dtype) ctx.dtype = *dtype;
         return dtype.has_value();
       }},
  };
}

std::string Help(const std::vector<Flag>& flags) {
  std::string help = std::string("usage:\n") + kUsage + "flags:\n";
  for (const Flag& f : flags) {
    help += std::string("  --") + f.name + ": " + f.help + " (default " + f.default_value + ")\n";
  }
  return help;
}

int UsageError(const std::string& message) {
  std::cerr << "mambabev-bench: " << message << "\nusage:\n"
            << kUsage << "(mambabev-bench --help lists the flags)\n";
  return kExitUsageError;
}

// Parses argv into ctx and suites. The exit code when the program should stop (0 after --help),
// nullopt when it runs.
std::optional<int> ParseArguments(int argc, char** argv, BenchContext& ctx,
                                  std::set<std::string>& suites) {
  const std::vector<std::string> args(argv + 1, argv + argc);
  const std::vector<Flag> flags = Flags(ctx, suites);
  for (const std::string& arg : args) {
    if (arg == "--help" || arg == "-h") {
      std::cout << Help(flags);
      return 0;
    }
  }
  std::set<std::string> given;
  for (const std::string& arg : args) {
    const size_t eq = arg.find('=');
    const std::string name = arg.rfind("--", 0) == 0 ? arg.substr(2, eq - 2) : "";
    const auto flag =
        std::find_if(flags.begin(), flags.end(), [&](const Flag& f) { return name == f.name; });
    if (name.empty() || (flag != flags.end() && eq == std::string::npos && !flag->is_bool())) {
      return UsageError("expected --flag=value, got \"" + arg + "\"");
    }
    if (flag == flags.end()) return UsageError("unknown flag --" + name);
    if (!given.insert(name).second) return UsageError("--" + name + " given twice");
    const std::string value = eq == std::string::npos ? "true" : arg.substr(eq + 1);
    if (!flag->set(value)) {
      return UsageError("--" + name + ": expected " + flag->expected + ", got \"" + value + "\"");
    }
  }
  return std::nullopt;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace mambabev::bench;
  mambabev::KeepLargeAllocationsInHeap();  // as the server does
  BenchContext ctx;
  ctx.threads = static_cast<int>(std::thread::hardware_concurrency());
  std::set<std::string> suites;
  if (const std::optional<int> exit_code = ParseArguments(argc, argv, ctx, suites)) {
    return *exit_code;
  }
  if (ctx.device.is_cuda() && !torch::cuda::is_available()) {
    std::cerr << "mambabev-bench: --device=" << ctx.device
              << " but this LibTorch sees no CUDA device\n";
    return 2;
  }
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
