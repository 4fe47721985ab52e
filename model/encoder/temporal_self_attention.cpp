#include "model/encoder/temporal_self_attention.h"

#include <cmath>

#include "model/attention/ms_deform_attn.h"

namespace mambabev {

namespace {

constexpr int64_t kQueue = 2;  // [previous, current]

// BEVFormer's initial offsets: head h points along angle 2*pi*h/heads (scaled so the longer
// coordinate is 1), point i at distance i + 1 cells, the same for both queue entries.
torch::Tensor InitialOffsets(int64_t heads, int64_t points) {
  const torch::Tensor thetas = torch::arange(heads, torch::kFloat32) * (2.0 * M_PI / heads);
  torch::Tensor grid = torch::stack({thetas.cos(), thetas.sin()}, -1);
  grid = grid / std::get<0>(grid.abs().max(-1, true));
  grid = grid.view({heads, 1, 1, 2}).repeat({1, kQueue, points, 1});
  const torch::Tensor scale = torch::arange(1, points + 1, torch::kFloat32).view({1, 1, points, 1});
  return (grid * scale).reshape({-1});
}

}  // namespace

TemporalSelfAttentionImpl::TemporalSelfAttentionImpl(const ModelConfig& config)
    : embed_dims_(config.embed_dims),
      heads_(config.tsa_heads),
      points_(config.tsa_points),
      bev_h_(config.bev_h),
      bev_w_(config.bev_w) {
  const int64_t c = embed_dims_;
  sampling_offsets = register_module(
      "sampling_offsets", torch::nn::Linear(kQueue * c, kQueue * heads_ * points_ * 2));
  attention_weights =
      register_module("attention_weights", torch::nn::Linear(kQueue * c, kQueue * heads_ * points_));
  value_proj = register_module("value_proj", torch::nn::Linear(c, c));
  output_proj = register_module("output_proj", torch::nn::Linear(c, c));
  dropout = register_module("dropout", torch::nn::Dropout(config.dropout));
  torch::NoGradGuard no_grad;
  sampling_offsets->weight.zero_();
  sampling_offsets->bias.copy_(InitialOffsets(heads_, points_));
  attention_weights->weight.zero_();
  attention_weights->bias.zero_();
  for (const torch::nn::Linear& proj : {value_proj, output_proj}) {
    torch::nn::init::xavier_uniform_(proj->weight);
    proj->bias.zero_();
  }
}

torch::Tensor TemporalSelfAttentionImpl::forward(const torch::Tensor& query,
                                                 const torch::Tensor& query_pos,
                                                 const torch::Tensor& previous,
                                                 const torch::Tensor& current,
                                                 const torch::Tensor& reference) {
  const int64_t b = query.size(0), q = query.size(1);
  const torch::Tensor joint = torch::cat({previous, query + query_pos}, -1);  // [B, Q, 2C]
  // Output layout of both projections: head, queue entry, point (, xy).
  const torch::Tensor offsets =
      sampling_offsets(joint).view({b, q, heads_, kQueue, 1, points_, 2});
  const torch::Tensor weights = attention_weights(joint)
                                    .view({b, q, heads_, kQueue, points_})
                                    .softmax(-1)
                                    .view({b, q, heads_, kQueue, 1, points_});
  const torch::Tensor normalizer =
      torch::tensor({static_cast<float>(bev_w_), static_cast<float>(bev_h_)}, query.options());
  const torch::Tensor centre = reference.to(query.scalar_type()).view({b, q, 1, 1, 1, 2});
  const LevelShapes shape = {{bev_h_, bev_w_}};
  const int64_t head_dim = embed_dims_ / heads_;
  const auto sample = [&](const torch::Tensor& entry, int64_t index) {
    const torch::Tensor v = value_proj(entry).view({b, entry.size(1), heads_, head_dim});
    const torch::Tensor at = centre + offsets.select(3, index) / normalizer;
    return MultiScaleDeformableSample(v, shape, at, weights.select(3, index));
  };
  const torch::Tensor fused = (sample(previous, 0) + sample(current, 1)) / static_cast<double>(kQueue);
  return dropout(output_proj(fused)) + query;
}

}  // namespace mambabev
