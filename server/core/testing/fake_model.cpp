#include "server/core/testing/fake_model.h"

#include <torch/torch.h>

namespace mambabev::server {

absl::StatusOr<std::vector<ModelResult>> FakeModel::Run(const std::vector<ModelSample>& batch) {
  int step = 0;
  {
    absl::MutexLock lock(&mu_);
    BatchRecord record;
    for (const ModelSample& s : batch) record.emplace_back(s.session_id, s.frame_index);
    batches_.push_back(std::move(record));
    step = static_cast<int>(batches_.size());
    mu_.Await(absl::Condition(
        +[](bool* blocked) { return !*blocked; }, &blocked_));
  }
  if (options_.fail_on_step > 0 && step >= options_.fail_on_step &&
      step < options_.fail_on_step + options_.fail_steps) {
    return absl::InternalError("fake model failure on step " + std::to_string(step));
  }
  std::vector<ModelResult> results;
  results.reserve(batch.size());
  for (const ModelSample& s : batch) results.push_back(RunSample(s));
  return results;
}

ModelResult FakeModel::RunSample(const ModelSample& sample) const {
  torch::NoGradGuard no_grad;
  const bool has_history = sample.prev_bev.defined();
  const torch::Tensor base = has_history
                                 ? sample.prev_bev
                                 : torch::zeros({options_.bev_cells, options_.embed_dims});
  ModelResult out;
  out.bev = base + 1.0f + sample.images.mean();
  const float x = static_cast<float>(sample.frame_index);
  const float y = has_history ? 1.0f : 0.0f;
  out.detections.boxes = torch::tensor({x, y, 0.5f, 2.0f, 4.0f, 1.5f, 0.25f, 3.0f, 4.0f,  //
                                        1.0f, 2.0f, 0.0f, 0.5f, 0.5f, 1.8f, 0.0f, 0.1f, 0.0f})
                             .reshape({2, 9});
  out.detections.scores = torch::tensor({0.9f, 0.2f});
  out.detections.labels = torch::tensor({int64_t{0}, int64_t{8}});
  out.detections.query_index = torch::tensor({int64_t{0}, int64_t{1}});
  return out;
}

void FakeModel::Block() {
  absl::MutexLock lock(&mu_);
  blocked_ = true;
}

void FakeModel::Unblock() {
  absl::MutexLock lock(&mu_);
  blocked_ = false;
}

void FakeModel::WaitForCalls(int calls) {
  absl::MutexLock lock(&mu_);
  auto reached = [this, calls]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return static_cast<int>(batches_.size()) >= calls;
  };
  mu_.Await(absl::Condition(&reached));
}

std::vector<FakeModel::BatchRecord> FakeModel::batches() const {
  absl::MutexLock lock(&mu_);
  return batches_;
}

}  // namespace mambabev::server
