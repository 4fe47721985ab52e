#include "train/detection_loss.h"

#include <algorithm>

namespace mambabev {

torch::Tensor SigmoidFocalLoss(const torch::Tensor& logits, const torch::Tensor& targets,
                               double alpha, double gamma) {
  const torch::Tensor p = logits.sigmoid();
  const torch::Tensor pt = (1 - p) * targets + p * (1 - targets);
  const torch::Tensor weight = (alpha * targets + (1 - alpha) * (1 - targets)) * pt.pow(gamma);
  const torch::Tensor bce = torch::binary_cross_entropy_with_logits(
      logits, targets, /*weight=*/{}, /*pos_weight=*/{}, at::Reduction::None);
  return bce * weight;
}

LayerLoss LayerDetectionLoss(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                             const std::vector<DetectionTargets>& targets,
                             const DetectionLossOptions& options, int64_t* num_matched,
                             std::vector<Assignment>* assignments) {
  TORCH_CHECK(cls_logits.size(0) == static_cast<int64_t>(targets.size()), "cls_logits has ",
              cls_logits.size(0), " samples, targets ", targets.size());
  const auto device = cls_logits.device();
  const torch::Tensor code_weights =
      torch::tensor(std::vector<double>(options.code_weights.begin(), options.code_weights.end()),
                    box_codes.options());
  torch::Tensor cls_sum = torch::zeros({}, cls_logits.options());
  torch::Tensor box_sum = torch::zeros({}, box_codes.options());
  int64_t matched = 0;
  if (assignments != nullptr) assignments->clear();
  for (size_t b = 0; b < targets.size(); ++b) {
    const auto i = static_cast<int64_t>(b);
    const torch::Tensor logits = cls_logits[i], codes = box_codes[i];
    const Assignment assignment = HungarianMatch(logits, codes, targets[b], options.match);
    const torch::Tensor queries = assignment.query_index.to(device);
    const torch::Tensor gts = assignment.target_index.to(device);
    matched += queries.numel();

    torch::Tensor one_hot = torch::zeros_like(logits);
    if (queries.numel() > 0) {
      const torch::Tensor labels = targets[b].labels.to(device).index_select(0, gts);
      one_hot.index_put_({queries, labels}, 1.0);
    }
    cls_sum = cls_sum + SigmoidFocalLoss(logits, one_hot, options.focal_alpha,
                                         options.focal_gamma).sum();

    const torch::Tensor pred = codes.index_select(0, queries);
    const torch::Tensor gt = targets[b].codes.to(device, codes.scalar_type()).index_select(0, gts);
    box_sum = box_sum + ((pred - gt).abs() * code_weights).sum();
    if (assignments != nullptr) assignments->push_back(assignment);
  }
  if (num_matched != nullptr) *num_matched = matched;
  const double n = static_cast<double>(std::max<int64_t>(matched, 1));
  return LayerLoss{options.cls_weight * cls_sum / n, options.box_weight * box_sum / n};
}

DetectionLoss ComputeDetectionLoss(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                                   const std::vector<DetectionTargets>& targets,
                                   const DetectionLossOptions& options) {
  TORCH_CHECK(cls_logits.dim() == 4 && box_codes.dim() == 4,
              "cls_logits and box_codes must be [L, B, Q, *]");
  DetectionLoss loss;
  loss.total = torch::zeros({}, cls_logits.options());
  const int64_t layers = cls_logits.size(0);
  for (int64_t l = 0; l < layers; ++l) {
    LayerLoss layer = LayerDetectionLoss(cls_logits[l], box_codes[l], targets, options,
                                         &loss.num_matched,
                                         l + 1 == layers ? &loss.last_layer_assignments : nullptr);
    loss.total = loss.total + layer.cls + layer.box;
    loss.layers.push_back(std::move(layer));
  }
  return loss;
}

}  // namespace mambabev
