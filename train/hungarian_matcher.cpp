#include "train/hungarian_matcher.h"

#include <vector>

#include "tools/eval/hungarian.h"

namespace mambabev {

torch::Tensor MatchingCost(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                           const DetectionTargets& targets, const MatchCostOptions& options) {
  torch::NoGradGuard no_grad;
  const torch::Tensor p = cls_logits.detach().to(torch::kCPU, torch::kFloat64).sigmoid();
  const torch::Tensor pos = -(p + options.eps).log() * options.alpha * (1 - p).pow(options.gamma);
  const torch::Tensor neg =
      -(1 - p + options.eps).log() * (1 - options.alpha) * p.pow(options.gamma);
  const torch::Tensor focal = (pos - neg).index_select(1, targets.labels);  // [Q, G]

  const torch::Tensor pred =
      box_codes.detach().to(torch::kCPU, torch::kFloat64).narrow(1, 0, options.box_dims);
  const torch::Tensor gt = targets.codes.to(torch::kFloat64).narrow(1, 0, options.box_dims);
  const torch::Tensor l1 = (pred.unsqueeze(1) - gt.unsqueeze(0)).abs().sum(2);  // [Q, G]

  const torch::Tensor cost = options.cls_weight * focal + options.box_weight * l1;
  return torch::nan_to_num(cost, /*nan=*/100.0, /*posinf=*/100.0, /*neginf=*/-100.0);
}

Assignment HungarianMatch(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                          const DetectionTargets& targets, const MatchCostOptions& options) {
  const torch::Tensor cost = MatchingCost(cls_logits, box_codes, targets, options).contiguous();
  const auto rows = static_cast<int>(cost.size(0)), cols = static_cast<int>(cost.size(1));
  std::vector<int64_t> queries, gts;
  if (cols > 0 && rows > 0) {
    const double* data = cost.data_ptr<double>();
    const std::vector<int> column_of_row =
        SolveAssignment(rows, cols, std::vector<double>(data, data + cost.numel()));
    for (int q = 0; q < rows; ++q) {
      if (column_of_row[static_cast<size_t>(q)] < 0) continue;
      queries.push_back(q);
      gts.push_back(column_of_row[static_cast<size_t>(q)]);
    }
  }
  return Assignment{torch::tensor(queries, torch::kInt64).reshape({-1}),
                    torch::tensor(gts, torch::kInt64).reshape({-1})};
}

}  // namespace mambabev
