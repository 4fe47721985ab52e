// Spatial cross-attention (BEVFormer): every BEV pillar reads the image features of the cameras
// it projects into, by multi-scale deformable sampling around its projected height anchors.
//
// Per camera, only the queries whose pillar hits it are sampled ("rebatched" to the longest
// list in the batch); their outputs are summed over cameras, divided by the number of cameras
// hit (min 1), projected (output_proj), dropped out and added to the input.
// Names: attentions.1 of a BEVFormer encoder layer (deformable_attention.{sampling_offsets,
// attention_weights, value_proj}, output_proj).
#pragma once

#include <torch/torch.h>

#include "model/attention/ms_deform_attn.h"
#include "model/core/config.h"
#include "model/encoder/bev_geometry.h"

namespace mambabev {

// BEVFormer's MSDeformableAttention3D: offsets/weights from the query, `points` samples per head
// and level spread over the pillar's anchors (points / pillar_points per anchor).
class DeformableAttention3DImpl : public torch::nn::Module {
 public:
  DeformableAttention3DImpl(int64_t embed_dims, int64_t heads, int64_t levels, int64_t points);

  // query [N, Q, C]; reference_uv [N, Q, P_anchor, 2] normalised; value [N, S, C] (flattened
  // levels). Returns [N, Q, C] (no output projection).
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& reference_uv,
                        const torch::Tensor& value, const LevelShapes& shapes);

  torch::nn::Linear sampling_offsets{nullptr}, attention_weights{nullptr}, value_proj{nullptr};

 private:
  int64_t embed_dims_, heads_, levels_, points_;
};
TORCH_MODULE(DeformableAttention3D);

class SpatialCrossAttentionImpl : public torch::nn::Module {
 public:
  SpatialCrossAttentionImpl(const ModelConfig& config, int64_t levels);

  // query, query_pos: [B, HW, C] (query_pos undefined: none, as in BEVFormer); features: [B, Ncam, S, C] (flattened levels, camera and
  // level embeddings already added); projection from ProjectPillars. Returns [B, HW, C].
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& query_pos,
                        const torch::Tensor& features, const LevelShapes& shapes,
                        const PillarProjection& projection);

 private:
  DeformableAttention3D deformable_attention{nullptr};
  torch::nn::Linear output_proj{nullptr};
  torch::nn::Dropout dropout{nullptr};
};
TORCH_MODULE(SpatialCrossAttention);

}  // namespace mambabev
