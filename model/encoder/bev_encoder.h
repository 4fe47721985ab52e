// The BEV encoder: a stack of BEVFormer-style layers with TemporalMamba in place of temporal
// self-attention. Layer order: TemporalMamba -> LN -> spatial cross-attention -> LN -> FFN -> LN
// (without temporal fusion: SCA -> LN -> FFN -> LN).
// Names follow BEVFormer: layers.N.attentions.{0,1}, layers.N.ffns.0.layers.*, layers.N.norms.{0,1,2}.
#pragma once

#include <torch/torch.h>

#include "model/core/config.h"
#include "model/core/feed_forward.h"
#include "model/encoder/bev_geometry.h"
#include "model/encoder/spatial_cross_attention.h"
#include "model/encoder/temporal_mamba.h"

namespace mambabev {

// Everything one encoder layer reads besides its query.
struct EncoderContext {
  torch::Tensor bev_pos;       // [B, HW, C]
  torch::Tensor aligned_prev;  // [B, HW, C] previous BEV in the current frame (zeros if none)
  torch::Tensor has_prev;      // [B] bool
  torch::Tensor features;      // [B, Ncam, S, C] image features, levels flattened
  LevelShapes shapes;          // feature level sizes
  PillarProjection projection;
};

class EncoderLayerImpl : public torch::nn::Module {
 public:
  EncoderLayerImpl(const ModelConfig& config, int64_t levels);
  torch::Tensor forward(const torch::Tensor& query, const EncoderContext& context);

 private:
  TemporalMamba temporal{nullptr};        // attentions.0 (absent without temporal fusion)
  SpatialCrossAttention spatial{nullptr};  // attentions.1
  torch::nn::ModuleList ffns;
  torch::nn::LayerNorm norm_temporal{nullptr}, norm_spatial{nullptr}, norm_ffn{nullptr};
};
TORCH_MODULE(EncoderLayer);

class BevEncoderImpl : public torch::nn::Module {
 public:
  BevEncoderImpl(const ModelConfig& config, int64_t levels);

  // bev_query [B, HW, C]; ego2img [B, Ncam, 4, 4]; the rest of the context is filled here from
  // the arguments. Returns the BEV map [B, HW, C].
  torch::Tensor forward(const torch::Tensor& bev_query, EncoderContext context,
                        const torch::Tensor& ego2img);

 private:
  ModelConfig config_;
  torch::nn::ModuleList layers;
};
TORCH_MODULE(BevEncoder);

}  // namespace mambabev
