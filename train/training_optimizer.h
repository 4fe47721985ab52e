// AdamW over a network's trainable parameters with BEVFormer's optimizer settings
// (projects/configs/bevformer/bevformer_tiny.py: AdamW lr 2e-4, weight_decay 0.01 on every
// parameter, paramwise_cfg custom_keys img_backbone lr_mult 0.1; optimizer_config grad_clip
// max_norm 35, norm_type 2). Betas (0.9, 0.999) and eps 1e-8 are PyTorch's AdamW defaults,
// which the config keeps.
//
// Two parameter groups: parameters whose name starts with "img_backbone." (lr * backbone_lr_mult)
// and the rest (lr). The optimiser state (per parameter: step, exp_avg, exp_avg_sq) round-trips
// through named tensors for checkpoints:
//   "step/<parameter name>"        int64 [1]
//   "exp_avg/<parameter name>"     the parameter's shape and dtype
//   "exp_avg_sq/<parameter name>"  the parameter's shape and dtype
//
// Threading: one thread at a time, the one that trains the network.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"

namespace mambabev {

struct OptimizerOptions {
  double lr = 2e-4;
  double weight_decay = 0.01;
  double backbone_lr_mult = 0.1;
  double max_grad_norm = 35.0;  // L2 norm over every gradient; <= 0 disables clipping

  // "" when valid, else the first problem ("lr must be positive; was 0").
  std::string Problem() const;
};

class TrainingOptimizer {
 public:
  // Holds the module's parameters that require gradients (the module must outlive this).
  TrainingOptimizer(torch::nn::Module& module, const OptimizerOptions& options);

  // Sets the learning rate of this iteration: lr for the head groups, lr * backbone_lr_mult for
  // the backbone.
  void SetLearningRate(double lr);
  // Clips the gradients to max_grad_norm (when positive) and returns their L2 norm before
  // clipping (non-finite when a gradient is).
  double ClipGradients();
  void Step() { adamw_->step(); }
  void ZeroGrad() { adamw_->zero_grad(); }

  // The state as named tensors (CPU copies); empty entries for parameters never stepped.
  std::map<std::string, torch::Tensor> StateTensors() const;
  // Replaces the state from StateTensors() output. InvalidArgument naming the first missing or
  // mis-shaped tensor; nothing is changed then.
  absl::Status LoadStateTensors(const std::map<std::string, torch::Tensor>& tensors);

  const std::vector<std::pair<std::string, torch::Tensor>>& parameters() const { return params_; }
  const OptimizerOptions& options() const { return options_; }

 private:
  OptimizerOptions options_;
  std::vector<std::pair<std::string, torch::Tensor>> params_;  // name, parameter
  std::unique_ptr<torch::optim::AdamW> adamw_;
  std::vector<double> group_lr_mult_;  // per parameter group
};

}  // namespace mambabev
