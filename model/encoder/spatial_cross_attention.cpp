#include "model/encoder/spatial_cross_attention.h"

#include <cmath>

namespace mambabev {

namespace {

// Deformable-DETR's initial offsets: head h points along angle 2*pi*h/heads, point i at
// distance i + 1 (in feature cells), identical across levels.
torch::Tensor DirectionalGridBias(int64_t heads, int64_t levels, int64_t points) {
  const torch::Tensor thetas = torch::arange(heads, torch::kFloat32) * (2.0 * M_PI / heads);
  torch::Tensor grid = torch::stack({thetas.cos(), thetas.sin()}, -1);
  grid = grid / std::get<0>(grid.abs().max(-1, true));
  grid = grid.view({heads, 1, 1, 2}).repeat({1, levels, points, 1});
  const torch::Tensor scale = torch::arange(1, points + 1, torch::kFloat32).view({1, 1, points, 1});
  return (grid * scale).reshape({-1});
}

}  // namespace

DeformableAttention3DImpl::DeformableAttention3DImpl(int64_t embed_dims, int64_t heads,
                                                     int64_t levels, int64_t points)
    : embed_dims_(embed_dims), heads_(heads), levels_(levels), points_(points) {
  sampling_offsets = register_module("sampling_offsets",
                                     torch::nn::Linear(embed_dims, heads * levels * points * 2));
  attention_weights =
      register_module("attention_weights", torch::nn::Linear(embed_dims, heads * levels * points));
  value_proj = register_module("value_proj", torch::nn::Linear(embed_dims, embed_dims));
  torch::NoGradGuard no_grad;
  sampling_offsets->weight.zero_();
  sampling_offsets->bias.copy_(DirectionalGridBias(heads, levels, points));
  attention_weights->weight.zero_();
  attention_weights->bias.zero_();
  torch::nn::init::xavier_uniform_(value_proj->weight);
  value_proj->bias.zero_();
}

torch::Tensor DeformableAttention3DImpl::forward(const torch::Tensor& query,
                                                 const torch::Tensor& reference_uv,
                                                 const torch::Tensor& value,
                                                 const LevelShapes& shapes) {
  const int64_t n = query.size(0), q = query.size(1), s = value.size(1);
  const int64_t anchors = reference_uv.size(2);
  const torch::Tensor v = value_proj(value).view({n, s, heads_, embed_dims_ / heads_});
  torch::Tensor offsets = sampling_offsets(query).view({n, q, heads_, levels_, points_, 2});
  const torch::Tensor weights = attention_weights(query)
                                    .view({n, q, heads_, levels_ * points_})
                                    .softmax(-1)
                                    .view({n, q, heads_, levels_, points_});
  std::vector<float> wh;
  for (const auto& [h, w] : shapes) {
    wh.push_back(static_cast<float>(w));
    wh.push_back(static_cast<float>(h));
  }
  const torch::Tensor normalizer =
      torch::tensor(wh, query.options()).view({1, 1, 1, levels_, 1, 2});
  offsets = (offsets / normalizer).view({n, q, heads_, levels_, points_ / anchors, anchors, 2});
  const torch::Tensor locations =
      (reference_uv.view({n, q, 1, 1, 1, anchors, 2}) + offsets)
          .view({n, q, heads_, levels_, points_, 2});
  return MultiScaleDeformableSample(v, shapes, locations, weights);
}

SpatialCrossAttentionImpl::SpatialCrossAttentionImpl(const ModelConfig& config, int64_t levels) {
  deformable_attention = register_module(
      "deformable_attention",
      DeformableAttention3D(config.embed_dims, config.sca_heads, levels, config.sca_points));
  output_proj = register_module("output_proj", torch::nn::Linear(config.embed_dims, config.embed_dims));
  dropout = register_module("dropout", torch::nn::Dropout(config.dropout));
  torch::NoGradGuard no_grad;
  torch::nn::init::xavier_uniform_(output_proj->weight);
  output_proj->bias.zero_();
}

torch::Tensor SpatialCrossAttentionImpl::forward(const torch::Tensor& query,
                                                 const torch::Tensor& query_pos,
                                                 const torch::Tensor& features,
                                                 const LevelShapes& shapes,
                                                 const PillarProjection& projection) {
  const int64_t b = query.size(0), hw = query.size(1), c = query.size(2);
  const int64_t cams = features.size(1), anchors = projection.uv.size(3);
  const torch::Tensor hits = projection.hits;             // [B, Ncam, HW]
  const torch::Tensor per_camera = hits.sum(-1);          // [B, Ncam]
  const int64_t max_len = std::max<int64_t>(1, per_camera.max().item<int64_t>());

  // Indices of each camera's hit queries first (stable), truncated to the longest list.
  const torch::Tensor order =
      std::get<1>(torch::sort(hits.to(torch::kInt32), /*stable=*/true, /*dim=*/-1, /*descending=*/true))
          .narrow(-1, 0, max_len);                                         // [B, Ncam, L]
  const torch::Tensor valid =
      torch::arange(max_len, order.options()).view({1, 1, -1}) < per_camera.unsqueeze(-1);

  const torch::Tensor q =
      (query_pos.defined() ? query + query_pos : query).unsqueeze(1).expand({b, cams, hw, c});
  const torch::Tensor q_rebatch =
      q.gather(2, order.unsqueeze(-1).expand({b, cams, max_len, c})).reshape({b * cams, max_len, c});
  const torch::Tensor uv_rebatch =
      projection.uv.gather(2, order.view({b, cams, max_len, 1, 1}).expand({b, cams, max_len, anchors, 2}))
          .reshape({b * cams, max_len, anchors, 2});
  const torch::Tensor value = features.reshape({b * cams, features.size(2), c});

  torch::Tensor sampled = deformable_attention(q_rebatch, uv_rebatch, value, shapes)
                              .view({b, cams, max_len, c});
  sampled = sampled * valid.unsqueeze(-1).to(sampled.scalar_type());

  // Scatter back to BEV queries and average over the cameras hit.
  const torch::Tensor flat_index =
      (order + torch::arange(b, order.options()).view({b, 1, 1}) * hw).reshape({-1});
  torch::Tensor slots = torch::zeros({b * hw, c}, sampled.options())
                            .index_add(0, flat_index, sampled.reshape({-1, c}))
                            .view({b, hw, c});
  const torch::Tensor count = hits.sum(1).clamp_min(1).unsqueeze(-1).to(slots.scalar_type());
  slots = slots / count;
  return dropout(output_proj(slots)) + query;
}

}  // namespace mambabev
