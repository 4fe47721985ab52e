// One-to-one assignment of decoder queries to ground-truth boxes, BEVFormer's
// HungarianAssigner3D (projects/mmdet3d_plugin/core/bbox/assigners/hungarian_assigner_3d.py),
// solved exactly by SolveAssignment (tools/eval/hungarian.h).
//
// Cost of query q and box g (train_cfg.pts.assigner in projects/configs/bevformer/
// bevformer_tiny.py: FocalLossCost weight 2.0, BBox3DL1Cost weight 0.25, IoUCost weight 0):
//   p = sigmoid(logit[q, label_g])
//   focal(q, g) = alpha * (1 - p)^gamma * -log(p + eps) - (1 - alpha) * p^gamma * -log(1 - p + eps)
//   l1(q, g)    = sum over the first 8 code entries k of |code[q, k] - target[g, k]|
//                 (the assigner compares bbox_pred[:, :8]: no velocity)
//   cost        = cls_weight * focal + box_weight * l1
// mmdet's FocalLossCost defaults: alpha 0.25, gamma 2, eps 1e-12. Non-finite costs become 100
// (-100 for -inf), as the assigner's nan_to_num does before solving.
//
// Threading: pure functions; no gradients flow through the cost.
#pragma once

#include <torch/torch.h>

#include "train/detection_targets.h"

namespace mambabev {

struct MatchCostOptions {
  double cls_weight = 2.0;
  double box_weight = 0.25;
  double alpha = 0.25;
  double gamma = 2.0;
  double eps = 1e-12;
  int64_t box_dims = 8;  // leading code entries compared by the L1 cost
};

// cls_logits [Q, num_classes], box_codes [Q, 10] (one sample, one decoder layer) -> cost
// [Q, G] float64 on the CPU, detached, non-finite values replaced as above.
torch::Tensor MatchingCost(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                           const DetectionTargets& targets, const MatchCostOptions& options);

// The matched pairs: min(Q, G) of them, ordered by query index.
struct Assignment {
  torch::Tensor query_index;   // [M] int64
  torch::Tensor target_index;  // [M] int64, into the targets
};

// The minimum-cost assignment of MatchingCost. G = 0 gives M = 0.
Assignment HungarianMatch(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                          const DetectionTargets& targets, const MatchCostOptions& options);

}  // namespace mambabev
