// Whole-model forward latency per preset and batch size (eval mode, no grad, BN folded), on
// ctx.device with weights, images and the previous map in ctx.dtype, on the nuScenes-like rig so spatial cross-attention samples realistic pillar hits. For every
// "<p>-e2e" preset measured next to "<p>", one more record gives the cost of the motion and
// planning heads as the ratio of the two medians (same run, same batch).
#include <torch/torch.h>

#include <map>
#include <utility>

#include "bench/suites.h"
#include "model/core/camera_rig.h"
#include "model/mambabev.h"

namespace mambabev::bench {

namespace {

// On the CPU in float32; ToDevice moves it.
BatchInput RigBatch(const ModelConfig& c, int64_t batch, bool with_history) {
  BatchInput in = ZeroBatchInput(c, batch, torch::kCPU);
  in.images = torch::randn_like(in.images);
  const auto rig = NuScenesLikeRig();
  const double scale = static_cast<double>(c.content_width) / 1600.0;
  for (int64_t cam = 0; cam < c.num_cameras; ++cam) {
    const Mat4 m = EgoToImage(rig[static_cast<size_t>(cam) % rig.size()], scale);
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) in.ego2img.select(1, cam).select(1, i).select(1, j).fill_(m[i][j]);
  }
  in.prev_bev = torch::randn_like(in.prev_bev);
  in.has_prev.fill_(with_history);
  return in;
}

// Images and the previous map in the model's dtype, the geometry in float32 (BatchInput).
BatchInput ToDevice(const BatchInput& in, const BenchContext& ctx) {
  BatchInput out;
  out.images = in.images.to(ctx.device, ctx.dtype);
  out.ego2img = in.ego2img.to(ctx.device);
  out.can_bus = in.can_bus.to(ctx.device);
  out.cur_to_prev = in.cur_to_prev.to(ctx.device);
  out.prev_bev = in.prev_bev.to(ctx.device, ctx.dtype);
  out.has_prev = in.has_prev.to(ctx.device);
  return out;
}

constexpr char kEndToEndSuffix[] = "-e2e";

// For each "<p>-e2e" with "<p>" also measured: the e2e / detection-only forward ratio per batch.
void PrintHeadOverheads(const std::map<std::pair<std::string, int64_t>, double>& ms) {
  const size_t suffix = sizeof(kEndToEndSuffix) - 1;
  for (const auto& [key, e2e_ms] : ms) {
    const std::string& preset = key.first;
    if (preset.size() <= suffix || preset.compare(preset.size() - suffix, suffix, kEndToEndSuffix) != 0) continue;
    const auto detection = ms.find({preset.substr(0, preset.size() - suffix), key.second});
    if (detection == ms.end()) continue;
    Record("e2e_heads")
        .Add("preset", preset)
        .Add("batch", key.second)
        .Add("detection_only_ms", detection->second)
        .Add("with_heads_ms", e2e_ms)
        .Add("ratio", e2e_ms / detection->second)
        .Print();
  }
}

}  // namespace

void RunForwardSuite(const BenchContext& ctx) {
  std::map<std::pair<std::string, int64_t>, double> medians;
  for (const std::string& preset : ctx.presets) {
    const ModelConfig c = Preset(preset);
    torch::manual_seed(0);
    MambaBEV model(c);
    model->to(ctx.device, ctx.dtype);
    model->eval();
    model->PrepareForInference();
    torch::NoGradGuard no_grad;
    for (int64_t batch : ctx.batch_sizes) {
      const BatchInput in = ToDevice(RigBatch(c, batch, /*with_history=*/true), ctx);
      // The base preset on a CPU takes minutes per call.
      const int repeats = preset.rfind("base", 0) == 0 && ctx.device.is_cpu() ? 1 : ctx.repeats;
      const double ms = DeviceMedianMs(ctx, [&] { model->forward(in); }, repeats);
      medians[{preset, batch}] = ms;
      Record("forward")
          .Add("preset", preset)
          .Add("batch", batch)
          .Add("device", ctx.device.str())
          .Add("dtype", ctx.dtype_name())
          .Add("threads", ctx.threads)
          .Add("repeats", repeats)
          .Add("forward_ms", ms)
          .Add("ms_per_frame", ms / static_cast<double>(batch))
          .Add("fps", 1000.0 * static_cast<double>(batch) / ms)
          .Print();
    }
  }
  PrintHeadOverheads(medians);
}

}  // namespace mambabev::bench
