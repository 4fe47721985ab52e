// Backbone suite: ResNet-50 (no fc) eval forward on the tiny preset's camera batch, one record per
// inference variant, and a 2048^3 matmul measured in the same run as the machine's reference
// throughput, all on ctx.device in ctx.dtype (the MKL-DNN variant: CPU float32 only). GFLOP counts are 2 * multiply-adds of the convolutions
// (ResNetImpl::ConvFlops). Compare with bench/torchvision_resnet50.py at the same --threads.
#include <ATen/Parallel.h>

#include <string>
#include <vector>

#include "bench/suites.h"
#include "model/backbone/resnet.h"

namespace mambabev::bench {
namespace {

constexpr int64_t kCameras = 6;
constexpr int64_t kHeight = 480;
constexpr int64_t kWidth = 800;
constexpr int64_t kMatmulSize = 2048;

void RunMatmul(const BenchContext& ctx) {
  c10::InferenceMode inference;
  const auto options = torch::TensorOptions().device(ctx.device).dtype(ctx.dtype);
  const torch::Tensor a = torch::randn({kMatmulSize, kMatmulSize}, options);
  const torch::Tensor b = torch::randn({kMatmulSize, kMatmulSize}, options);
  const double ms = DeviceMedianMs(ctx, [&] { torch::mm(a, b); }, ctx.repeats);
  const double flop = 2.0 * kMatmulSize * kMatmulSize * kMatmulSize;
  Record("matmul")
      .Add("n", kMatmulSize)
      .Add("device", ctx.device.str())
      .Add("dtype", ctx.dtype_name())
      .Add("threads", ctx.threads)
      .Add("median_ms", ms)
      .Add("gflop_per_s", flop / (ms * 1e6))
      .Print();
}

}  // namespace

void RunBackboneSuite(const BenchContext& ctx) {
  torch::manual_seed(0);
  ResNet net(50, std::vector<int64_t>{1, 2, 3, 4});
  net->to(ctx.device, ctx.dtype);
  net->eval();
  const torch::Tensor images = torch::randn({kCameras, 3, kHeight, kWidth}).to(ctx.device, ctx.dtype);
  const double gflop = kCameras * net->ConvFlops(kHeight, kWidth) / 1e9;
  const std::string input = std::to_string(kCameras) + "x3x" + std::to_string(kHeight) + "x" +
                            std::to_string(kWidth);
  struct Variant {
    const char* name;
    bool folded;
    ConvLayout layout;
  };
  const std::vector<Variant> variants = {{"eager", false, ConvLayout::kContiguous},
                                         {"bn_folded", true, ConvLayout::kContiguous},
                                         {"bn_folded_channels_last", true, ConvLayout::kChannelsLast},
                                         {"bn_folded_mkldnn", true, ConvLayout::kMkldnn}};
  c10::InferenceMode inference;
  const bool mkldnn_ok = ctx.device.is_cpu() && ctx.dtype == torch::kFloat;
  for (const Variant& v : variants) {
    if (v.layout == ConvLayout::kMkldnn && !mkldnn_ok) continue;  // CPU float32 only
    if (v.folded) {
      net->PrepareForInference(v.layout);
    } else {
      net->ClearInferenceCache();
    }
    const double ms = DeviceMedianMs(ctx, [&] { net->forward(images); }, ctx.repeats);
    Record("backbone")
        .Add("model", "resnet50")
        .Add("variant", v.name)
        .Add("input", input)
        .Add("device", ctx.device.str())
        .Add("dtype", ctx.dtype_name())
        .Add("threads", ctx.threads)
        .Add("repeats", ctx.repeats)
        .Add("median_ms", ms)
        .Add("conv_gflop", gflop)
        .Add("gflop_per_s", gflop * 1e3 / ms)
        .Print();
  }
  RunMatmul(ctx);
}

}  // namespace mambabev::bench
