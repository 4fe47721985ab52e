#include "model/head/agents.h"

namespace mambabev {

Agents SelectAgents(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                    const torch::Tensor& features, int64_t count) {
  TORCH_CHECK(cls_logits.dim() == 3, "cls_logits: expected [B, Q, K]");
  TORCH_CHECK(count >= 1 && count <= cls_logits.size(1), "agent count must be in [1, ",
              cls_logits.size(1), "]; was ", count);
  // max over classes of the logits ranks like the sigmoid scores (monotonic).
  const torch::Tensor best = std::get<0>(cls_logits.detach().max(-1));
  const torch::Tensor index = std::get<1>(best.topk(count, /*dim=*/1, /*largest=*/true, /*sorted=*/true));
  return GatherAgents(index, box_codes, features);
}

Agents GatherAgents(const torch::Tensor& query_index, const torch::Tensor& box_codes,
                    const torch::Tensor& features) {
  TORCH_CHECK(query_index.dim() == 2 && query_index.scalar_type() == torch::kInt64,
              "query_index: expected [B, A] int64");
  Agents agents;
  agents.query_index = query_index;
  const auto gather = [&](const torch::Tensor& t) {
    return t.gather(1, query_index.unsqueeze(-1).expand({-1, -1, t.size(-1)}));
  };
  agents.features = gather(features);
  agents.centres = gather(box_codes.detach()).narrow(-1, 0, 2).contiguous();
  return agents;
}

torch::Tensor NormalisedBevXy(const torch::Tensor& centres, const std::array<float, 6>& pc_range) {
  const auto opts = centres.options();
  const torch::Tensor lo = torch::tensor({pc_range[0], pc_range[1]}, opts);
  const torch::Tensor span = torch::tensor({pc_range[3] - pc_range[0], pc_range[4] - pc_range[1]}, opts);
  return ((centres - lo) / span).clamp(0.0, 1.0);
}

}  // namespace mambabev
