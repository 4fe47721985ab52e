// A deterministic, cheap InferenceModel for tests of everything above the network, and a
// record of the batches it ran.
//
// Outputs, per sample (no LibTorch module involved):
//   bev = prev_bev (or zeros [bev_cells, embed_dims] without history) + 1 + mean(images), so after
//         n frames with zero-mean images a session's BEV is n everywhere;
//   detections: two boxes: score 0.9, label 0 (car), box [frame_index, has_history, 0.5,
//         2, 4, 1.5, 0.25, 3, 4] (x, y, z, w, l, h, yaw, vx, vy); and score 0.2, label 8
//         (pedestrian), box [1, 2, 0, 0.5, 0.5, 1.8, 0, 0.1, 0] (speed 0.1 m/s).
// Failure: with fail_on_step = k, Run() calls k .. k + fail_steps - 1 (1-based) return INTERNAL.
// Gate: while Block() is in force, Run() waits (after recording its batch) until Unblock(), so
// a test can hold the worker and pile up frames without sleeping.
//
// Threading: Run() on the worker; every other method from any thread.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "server/core/inference_model.h"

namespace mambabev::server {

struct FakeModelOptions {
  int64_t bev_cells = 4;   // bev_h * bev_w
  int64_t embed_dims = 2;
  int fail_on_step = 0;    // 1-based Run() call that fails first; 0: never
  int fail_steps = 1;      // how many calls in a row fail from there
};

class FakeModel : public InferenceModel {
 public:
  // (session_id, frame_index) of each sample of one Run() call, in batch order.
  using BatchRecord = std::vector<std::pair<std::string, int64_t>>;

  explicit FakeModel(const FakeModelOptions& options) : options_(options) {}

  absl::StatusOr<std::vector<ModelResult>> Run(const std::vector<ModelSample>& batch) override;

  void Block();
  void Unblock();
  // Waits until Run() has been entered `calls` times in total.
  void WaitForCalls(int calls);
  std::vector<BatchRecord> batches() const;

 private:
  ModelResult RunSample(const ModelSample& sample) const;

  const FakeModelOptions options_;
  mutable absl::Mutex mu_;
  bool blocked_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<BatchRecord> batches_ ABSL_GUARDED_BY(mu_);
};

}  // namespace mambabev::server
