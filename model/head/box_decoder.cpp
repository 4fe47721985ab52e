#include "model/head/box_decoder.h"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace mambabev {
namespace {

[[noreturn]] void Invalid(const std::string& what) { throw std::invalid_argument(what); }

void CheckShapes(const torch::Tensor& cls_logits, const torch::Tensor& box_codes, int64_t dims) {
  if (cls_logits.dim() != dims)
    Invalid("cls_logits must have " + std::to_string(dims) + " dims; has " +
            std::to_string(cls_logits.dim()));
  if (box_codes.dim() != dims)
    Invalid("box_codes must have " + std::to_string(dims) + " dims; has " +
            std::to_string(box_codes.dim()));
  if (box_codes.size(-1) != 10)
    Invalid("box_codes must have 10 entries per query; has " + std::to_string(box_codes.size(-1)));
  for (int64_t d = 0; d < dims - 1; ++d)
    if (cls_logits.size(d) != box_codes.size(d))
      Invalid("cls_logits and box_codes disagree on dim " + std::to_string(d) + ": " +
              std::to_string(cls_logits.size(d)) + " vs " + std::to_string(box_codes.size(d)));
}

// [K, 10] box codes -> [K, 9] boxes x, y, z, w, l, h, yaw, vx, vy.
torch::Tensor BoxesFromCodes(const torch::Tensor& codes) {
  const torch::Tensor yaw = torch::atan2(codes.narrow(1, 6, 1), codes.narrow(1, 7, 1));
  return torch::cat({codes.narrow(1, 0, 2), codes.narrow(1, 4, 1), codes.narrow(1, 2, 2).exp(),
                     codes.narrow(1, 5, 1).exp(), yaw, codes.narrow(1, 8, 2)},
                    1);
}

}  // namespace

DecodeOptions DecodeOptions::FromConfig(const ModelConfig& config) {
  DecodeOptions options;
  options.max_detections = config.max_detections;
  options.post_center_range = config.post_center_range;
  return options;
}

void DecodeOptions::Validate() const {
  if (max_detections <= 0)
    Invalid("max_detections must be positive; was " + std::to_string(max_detections));
  if (!(score_threshold >= 0.0f && score_threshold <= 1.0f))
    Invalid("score_threshold must be in [0, 1]; was " + std::to_string(score_threshold));
  for (int axis = 0; axis < 3; ++axis)
    if (!(post_center_range[axis + 3] >= post_center_range[axis]))
      Invalid("post_center_range max must be >= min on every axis; axis " + std::to_string(axis) +
              " was [" + std::to_string(post_center_range[axis]) + ", " +
              std::to_string(post_center_range[axis + 3]) + "]");
}

Detections DecodeDetections(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                            const DecodeOptions& options) {
  options.Validate();
  CheckShapes(cls_logits, box_codes, 2);
  const int64_t num_classes = cls_logits.size(1);
  const torch::Tensor scores_all = torch::sigmoid(cls_logits.to(torch::kFloat32)).reshape({-1});
  const int64_t k = std::min(options.max_detections, scores_all.numel());
  const auto [top_scores, top_index] = scores_all.topk(k, /*dim=*/0, /*largest=*/true,
                                                       /*sorted=*/true);
  const torch::Tensor labels = top_index.remainder(num_classes);
  const torch::Tensor queries = top_index.div(num_classes, /*rounding_mode=*/"floor");
  const torch::Tensor boxes =
      BoxesFromCodes(box_codes.to(torch::kFloat32).index_select(0, queries));

  const auto& r = options.post_center_range;
  const torch::Tensor centres = boxes.narrow(1, 0, 3);
  const torch::Tensor low = torch::tensor({r[0], r[1], r[2]}, centres.options());
  const torch::Tensor high = torch::tensor({r[3], r[4], r[5]}, centres.options());
  const torch::Tensor keep = (centres >= low).all(1) & (centres <= high).all(1) &
                             (top_scores >= options.score_threshold);
  const torch::Tensor kept = keep.nonzero().squeeze(1);
  Detections out;
  out.boxes = boxes.index_select(0, kept);
  out.scores = top_scores.index_select(0, kept);
  out.labels = labels.index_select(0, kept);
  out.query_index = queries.index_select(0, kept);
  return out;
}

std::vector<Detections> DecodeDetectionsBatch(const torch::Tensor& cls_logits,
                                              const torch::Tensor& box_codes,
                                              const DecodeOptions& options) {
  CheckShapes(cls_logits, box_codes, 3);
  std::vector<Detections> out;
  out.reserve(static_cast<size_t>(cls_logits.size(0)));
  for (int64_t b = 0; b < cls_logits.size(0); ++b)
    out.push_back(DecodeDetections(cls_logits[b], box_codes[b], options));
  return out;
}

}  // namespace mambabev
