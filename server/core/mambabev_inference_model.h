// The real InferenceModel: MambaBEV under inference mode on one device.
//
// Run() stacks the samples into a BatchInput (prev_bev zeros and has_prev false where a sample
// has no history), moves it to the device (images and previous maps in the network's dtype),
// runs forward() under c10::InferenceMode, and returns per sample the decoded detections (CPU)
// and a float32 copy of its BEV map (on the device, owning its storage, usable outside inference
// mode). Any exception becomes INTERNAL.
//
// Threading: Run() from one thread at a time (the inference worker).
#pragma once

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "server/core/inference_model.h"
#include "server/core/model_loader.h"

namespace mambabev::server {

struct MambaBevModelOptions {
  // LibTorch intra-op threads (at::set_num_threads, process-wide). 0: the hardware's cores.
  // Must be non-negative.
  int intra_op_threads = 0;
  // Device the network runs on ("cpu", "cuda", "cuda:1").
  std::string device = "cpu";
  // The network's weights and activations: "float32", "float16" (CUDA only: this CPU LibTorch
  // has no float16 kernels) or "bfloat16". Detections are decoded in float32 whatever it is.
  std::string dtype = "float32";
  // Where sessions' BEV maps are kept (inference_model.h). kDevice by default: on a GPU it saves
  // two copies of the map per frame; kHost frees the device memory for larger batches.
  StateLocation state_location = StateLocation::kDevice;
  // The intra-op threads Create sets: intra_op_threads, or the hardware's cores for 0.
  int EffectiveIntraOpThreads() const;
};

// The device that holds BEV maps kept at `location` for a model on `model_device`.
torch::Device StateDevice(StateLocation location, torch::Device model_device);

class MambaBevInferenceModel : public InferenceModel {
 public:
  // Moves `model` to the device and dtype and sets the thread count. INVALID_ARGUMENT for a bad
  // option, device string or dtype (float16 off CUDA), or a scan the device cannot run
  // (mamba.scan "fused" off the CPU; checked before the device's presence); UNAVAILABLE when the
  // device does not exist.
  static absl::StatusOr<std::unique_ptr<MambaBevInferenceModel>> Create(
      LoadedModel model, const MambaBevModelOptions& options);

  absl::StatusOr<std::vector<ModelResult>> Run(const std::vector<ModelSample>& batch) override;
  StateLocation state_location() const override { return state_location_; }
  bool state_in_host_memory() const override { return state_device_.is_cpu(); }

 private:
  MambaBevInferenceModel(LoadedModel model, torch::Device device, torch::ScalarType dtype,
                         StateLocation state_location)
      : model_(std::move(model)),
        device_(device),
        dtype_(dtype),
        state_location_(state_location),
        state_device_(StateDevice(state_location, device)) {}
  BatchInput Stack(const std::vector<ModelSample>& batch) const;

  LoadedModel model_;
  torch::Device device_;
  torch::ScalarType dtype_;
  StateLocation state_location_;
  torch::Device state_device_;  // where Run() leaves the results' BEV maps
};

}  // namespace mambabev::server
