// Agent tokens: the decoder queries the end-to-end heads (motion forecasting and planning) read,
// with the centres of the boxes they predict.
//
// Inference reads the top-scoring queries (SelectAgents); training may read any queries, e.g.
// the ones matched to ground truth (GatherAgents). Centres are detached: the motion and planning
// losses do not move the boxes.
//
// Threading: pure functions; outputs are new tensors on the inputs' device.
#pragma once

#include <torch/torch.h>

#include <array>

namespace mambabev {

struct Agents {
  torch::Tensor query_index;  // [B, A] int64: the decoder query of each agent
  torch::Tensor features;     // [B, A, C]: its last-layer decoder output (differentiable)
  torch::Tensor centres;      // [B, A, 2]: its box centre x, y (m, ego frame), detached
};

// The `count` queries with the highest max-over-classes sigmoid score, per sample, in descending
// score order. cls_logits [B, Q, K], box_codes [B, Q, 10] (metric centres in 0..1),
// features [B, Q, C]; 1 <= count <= Q.
Agents SelectAgents(const torch::Tensor& cls_logits, const torch::Tensor& box_codes,
                    const torch::Tensor& features, int64_t count);

// The given queries: query_index [B, A] int64 (each in [0, Q)).
Agents GatherAgents(const torch::Tensor& query_index, const torch::Tensor& box_codes,
                    const torch::Tensor& features);

// Agent centres [..., 2] (m) -> normalised BEV coordinates in [0, 1] (x -> width, y -> height)
// over pc_range = {x_min, y_min, z_min, x_max, y_max, z_max}, clamped to the map.
torch::Tensor NormalisedBevXy(const torch::Tensor& centres, const std::array<float, 6>& pc_range);

}  // namespace mambabev
