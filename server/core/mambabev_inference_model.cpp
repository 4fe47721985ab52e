#include "server/core/mambabev_inference_model.h"

#include <torch/torch.h>

#include <cmath>
#include <optional>
#include <string>
#include <thread>

#include "absl/strings/str_cat.h"
#include "model/core/dtype_name.h"
#include "model/mamba2/mamba2.h"

namespace mambabev::server {

namespace {

torch::Tensor Mat4Tensor(const Mat4& m) {
  torch::Tensor t = torch::empty({4, 4});
  auto a = t.accessor<float, 2>();
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) a[i][j] = static_cast<float>(m[static_cast<size_t>(i)][static_cast<size_t>(j)]);
  return t;
}

// The detections moved to the CPU (forecasts too, when the model has the motion head).
Detections OnCpu(const Detections& d) {
  Detections out;
  out.boxes = d.boxes.cpu();
  out.scores = d.scores.cpu();
  out.labels = d.labels.cpu();
  out.query_index = d.query_index.cpu();
  if (d.forecasts.defined()) {
    out.forecasts = d.forecasts.cpu();
    out.forecast_scores = d.forecast_scores.cpu();
  }
  return out;
}

absl::StatusOr<torch::ScalarType> ParseDtype(const std::string& name, const torch::Device& device) {
  const std::optional<torch::ScalarType> dtype = DtypeFromName(name);
  if (!dtype.has_value()) {
    return absl::InvalidArgumentError(
        absl::StrCat("dtype: \"", name, "\" is not one of ", DtypeNames()));
  }
  if (*dtype == torch::kHalf && !device.is_cuda()) {
    return absl::InvalidArgumentError(
        "dtype: float16 needs a CUDA device (this CPU LibTorch has no float16 kernels; bfloat16 runs "
        "on the CPU)");
  }
  return *dtype;
}

}  // namespace

torch::Device StateDevice(StateLocation location, torch::Device model_device) {
  return location == StateLocation::kHost ? torch::Device(torch::kCPU) : model_device;
}

int MambaBevModelOptions::EffectiveIntraOpThreads() const {
  return intra_op_threads > 0 ? intra_op_threads
                              : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

absl::StatusOr<std::unique_ptr<MambaBevInferenceModel>> MambaBevInferenceModel::Create(
    LoadedModel model, const MambaBevModelOptions& options) {
  if (options.intra_op_threads < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("intra_op_threads must be non-negative; was ", options.intra_op_threads));
  }
  std::optional<torch::Device> device;
  try {
    device.emplace(options.device);
  } catch (const c10::Error&) {
    return absl::InvalidArgumentError(absl::StrCat("device: \"", options.device,
                                                   "\" is not a device name (cpu, cuda, cuda:N)"));
  }
  try {
    ResolveScanKernel(model.config.mamba.scan, device->type(), /*differentiable=*/false);
  } catch (const ConfigError& e) {
    return absl::InvalidArgumentError(e.what());
  }
  if (device->is_cuda() && !torch::cuda::is_available()) {
    return absl::UnavailableError(absl::StrCat("device ", options.device, ": CUDA is not available"));
  }
  const absl::StatusOr<torch::ScalarType> dtype = ParseDtype(options.dtype, *device);
  if (!dtype.ok()) return dtype.status();
  at::set_num_threads(options.EffectiveIntraOpThreads());
  model.network->to(*device, *dtype);
  model.network->PrepareForInference();
  return std::unique_ptr<MambaBevInferenceModel>(
      new MambaBevInferenceModel(std::move(model), *device, *dtype, options.state_location));
}

BatchInput MambaBevInferenceModel::Stack(const std::vector<ModelSample>& batch) const {
  const ModelConfig& c = model_.config;
  std::vector<torch::Tensor> images, ego2img, can, motion, prev;
  std::vector<uint8_t> has_prev;
  for (const ModelSample& s : batch) {
    images.push_back(s.images);
    ego2img.push_back(s.ego2img);
    can.push_back(torch::tensor(std::vector<float>(s.can_bus.begin(), s.can_bus.end())));
    motion.push_back(Mat4Tensor(s.cur_to_prev));
    has_prev.push_back(s.prev_bev.defined() ? 1 : 0);
    prev.push_back(s.prev_bev.defined()
                       ? s.prev_bev.to(device_, dtype_)
                       : torch::zeros({c.bev_h * c.bev_w, c.embed_dims},
                                      torch::TensorOptions().device(device_).dtype(dtype_)));
  }
  BatchInput in;
  in.images = torch::stack(images).to(device_, dtype_);
  in.ego2img = torch::stack(ego2img).to(device_);
  in.can_bus = torch::stack(can).to(device_);
  in.cur_to_prev = torch::stack(motion).to(device_);
  in.prev_bev = torch::stack(prev);
  in.has_prev = torch::tensor(std::vector<uint8_t>(has_prev)).to(torch::kBool).to(device_);
  return in;
}

absl::StatusOr<std::vector<ModelResult>> MambaBevInferenceModel::Run(
    const std::vector<ModelSample>& batch) {
  try {
    c10::InferenceMode inference_mode;
    const BatchOutput out = model_.network->forward(Stack(batch));
    const ModelConfig& c = model_.network->config();
    const int64_t future_step_us =
        c.motion_head || c.planning_head ? std::llround(static_cast<double>(c.future_step_s) * 1e6) : 0;
    std::vector<ModelResult> results(batch.size());
    for (size_t i = 0; i < batch.size(); ++i) {
      results[i].detections = OnCpu(out.detections[i]);
      results[i].bev = out.bev[static_cast<int64_t>(i)].to(state_device_, torch::kFloat32,
                                                           /*non_blocking=*/false, /*copy=*/true);
      if (out.plan.defined()) results[i].plan = out.plan[static_cast<int64_t>(i)].to(torch::kCPU, torch::kFloat32);
      results[i].future_step_us = future_step_us;
    }
    return results;
  } catch (const c10::Error& e) {
    // Without LibTorch's backtrace: the message goes to clients and into the log.
    return absl::InternalError(absl::StrCat("model forward failed: ", e.what_without_backtrace()));
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("model forward failed: ", e.what()));
  }
}

}  // namespace mambabev::server
