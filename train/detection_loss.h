// The detection head's training loss, BEVFormer's BEVFormerHead.loss
// (projects/mmdet3d_plugin/bevformer/dense_heads/bevformer_head.py) with the weights of
// projects/configs/bevformer/bevformer_tiny.py (loss_cls FocalLoss gamma 2, alpha 0.25,
// loss_weight 2.0; loss_bbox L1Loss loss_weight 0.25; loss_iou weight 0, so omitted) and the
// head's default code_weights [1, 1, 1, 1, 1, 1, 1, 1, 0.2, 0.2].
//
// Per decoder layer l, over the B samples of the batch:
//   match every sample's queries to its targets (HungarianMatch on that layer's outputs);
//   N = max(1, total matched pairs over the batch)  (the number of ground-truth boxes: every box
//       is matched while G <= Q)
//   cls_l = cls_weight * sum over samples, queries, classes of
//           SigmoidFocalLoss(logit, one_hot(matched label or none)) / N
//   box_l = box_weight * sum over matched pairs and code entries k of
//           code_weights[k] * |code[q, k] - target[g, k]| / N
// total = sum over every layer of cls_l + box_l (the auxiliary losses of layers 0..L-2 weigh as
// much as the last layer's, as in BEVFormer).
//
// Threading: pure functions; the returned scalars keep the autograd graph of the inputs.
#pragma once

#include <torch/torch.h>

#include <array>
#include <vector>

#include "train/detection_targets.h"
#include "train/hungarian_matcher.h"

namespace mambabev {

struct DetectionLossOptions {
  double focal_alpha = 0.25;
  double focal_gamma = 2.0;
  double cls_weight = 2.0;
  double box_weight = 0.25;
  std::array<double, 10> code_weights = {1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.2};
  MatchCostOptions match;
};

// mmdet's sigmoid focal loss, elementwise: with p = sigmoid(logits) and t the 0/1 targets,
//   pt = (1 - p) * t + p * (1 - t)
//   loss = BCEWithLogits(logits, t) * (alpha * t + (1 - alpha) * (1 - t)) * pt^gamma.
// logits and targets have the same shape; the result too.
torch::Tensor SigmoidFocalLoss(const torch::Tensor& logits, const torch::Tensor& targets,
                               double alpha, double gamma);

// Weighted, normalised losses of one decoder layer (scalars).
struct LayerLoss {
  torch::Tensor cls;
  torch::Tensor box;
};

struct DetectionLoss {
  torch::Tensor total;            // scalar: the sum of every layer's cls + box
  std::vector<LayerLoss> layers;  // one per decoder layer, the last layer last
  int64_t num_matched = 0;        // matched pairs over the batch (per layer; equal for every layer)
  // The last layer's matching, one per sample: the queries the end-to-end heads are trained on.
  std::vector<Assignment> last_layer_assignments;
};

// One layer: cls_logits [B, Q, C], box_codes [B, Q, 10], targets one per sample. `assignments`,
// when given, receives each sample's matching.
LayerLoss LayerDetectionLoss(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                             const std::vector<DetectionTargets>& targets,
                             const DetectionLossOptions& options, int64_t* num_matched = nullptr,
                             std::vector<Assignment>* assignments = nullptr);

// Every layer: cls_logits [L, B, Q, C], box_codes [L, B, Q, 10] (BatchOutput's), targets one
// per sample (on any device; moved to the outputs' device).
DetectionLoss ComputeDetectionLoss(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                                   const std::vector<DetectionTargets>& targets,
                                   const DetectionLossOptions& options);

}  // namespace mambabev
