// The seam between the batcher and the network: one call runs one batch of frames from
// different sessions. The real implementation wraps MambaBEV (mambabev_inference_model.h); tests
// use FakeModel (server/core/testing/fake_model.h).
//
// Threading: only the inference worker thread calls Run(), one call at a time.
#pragma once

#include <ATen/core/Tensor.h>

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "model/core/ego_motion.h"
#include "model/mambabev.h"

namespace mambabev::server {

// One frame of a batch, with its session's previous state already resolved.
struct ModelSample {
  // Identify the frame in logs and to test doubles; the model's output must not depend on them.
  std::string session_id;
  int64_t frame_index = 0;
  at::Tensor images;            // [Ncam, 3, image_height, image_width] float32, CPU, normalised
  at::Tensor ego2img;           // [Ncam, 4, 4] float32, CPU
  std::array<float, 18> can_bus{};  // BEVFormer layout (CanBusVector)
  Mat4 cur_to_prev = Identity4();   // current ego frame -> previous ego frame
  at::Tensor prev_bev;          // [bev_h * bev_w, embed_dims] float32; undefined: no history
};

// Where sessions' BEV maps are kept between their frames: the session store keeps
// ModelResult::bev where Run() leaves it.
enum class StateLocation {
  kDevice,  // the model's device: no copy per frame; on a GPU the maps take device memory
  kHost,    // CPU memory: on a GPU, each frame copies its map in and out; device memory stays free
};
const char* ToString(StateLocation location);  // "device", "host"
std::optional<StateLocation> StateLocationFromName(const std::string& name);

struct ModelResult {
  Detections detections;  // ego frame, descending score, at most the model's max_detections
  // [bev_h * bev_w, embed_dims] float32, owning its storage (not a view), where the model's
  // state_location() says.
  at::Tensor bev;
  // With the planning head: [kDrivingCommands, future_steps, 2] float32 CPU, ego frame (m).
  at::Tensor plan;
  // Time between consecutive forecast / plan positions, microseconds (0 without either head).
  int64_t future_step_us = 0;
};

class InferenceModel {
 public:
  virtual ~InferenceModel() = default;

  // Runs `batch` (1 <= size <= the batcher's max_batch_size); result i belongs to sample i and
  // equals what sample i alone would give. A failure (e.g. a LibTorch exception) is returned as
  // INTERNAL and fails the whole batch. Never throws.
  virtual absl::StatusOr<std::vector<ModelResult>> Run(const std::vector<ModelSample>& batch) = 0;

  // Where Run() leaves each result's BEV map, and whether that is host (CPU) memory, where the
  // memory bound counts it (docs/operations.md, "Memory bound").
  virtual StateLocation state_location() const { return StateLocation::kHost; }
  virtual bool state_in_host_memory() const { return true; }
};

}  // namespace mambabev::server
