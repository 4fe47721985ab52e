// The BEV encoder: a stack of BEVFormer layers whose temporal module is TemporalMamba
// (MambaBEV) or BEVFormer's temporal self-attention (temporal_module). Layer order: temporal
// module -> LN -> spatial cross-attention -> LN -> FFN -> LN (BEVFormer's ('self_attn', 'norm',
// 'cross_attn', 'norm', 'ffn', 'norm'); without temporal fusion: SCA -> LN -> FFN -> LN).
// Names follow BEVFormer: layers.N.attentions.{0,1}, layers.N.ffns.0.layers.*, layers.N.norms.{0,1,2}.
#pragma once

#include <torch/torch.h>

#include "model/core/config.h"
#include "model/core/feed_forward.h"
#include "model/encoder/bev_geometry.h"
#include "model/encoder/spatial_cross_attention.h"
#include "model/encoder/temporal_mamba.h"
#include "model/encoder/temporal_self_attention.h"

namespace mambabev {

// Everything one encoder layer reads besides its query.
struct EncoderContext {
  torch::Tensor bev_query;     // [B, HW, C] the encoder's input (set by BevEncoder::forward)
  torch::Tensor bev_pos;       // [B, HW, C]
  torch::Tensor aligned_prev;  // [B, HW, C] previous BEV in the current frame (zeros if none)
  torch::Tensor has_prev;      // [B] bool
  // Temporal self-attention only: each query's sampling centre in the BEV queue, [B, HW, 2]
  // normalised (BevReferencePoints, plus BevFormerShift under BEVFormer's alignment).
  torch::Tensor tsa_reference;
  torch::Tensor features;      // [B, Ncam, S, C] image features, levels flattened
  LevelShapes shapes;          // feature level sizes
  PillarProjection projection;
};

// Sets context.has_prev, aligned_prev and tsa_reference for a batch whose query is bev_query
// [B, HW, C]: prev_bev [B, HW, C] (undefined: no history in the batch), has_prev [B] bool,
// cur_to_prev [B, 4, 4] float32. Under the rigid alignment the previous map is warped by
// AlignPreviousBev and the reference points are the cell centres; under BEVFormer's it is rotated
// (RotatePreviousBev) and the reference points are shifted (BevFormerShift), samples without
// history unshifted. aligned_prev is zeros where nothing is fused.
void SetPreviousBev(EncoderContext& context, const torch::Tensor& bev_query,
                    const torch::Tensor& prev_bev, const torch::Tensor& has_prev,
                    const torch::Tensor& cur_to_prev, const ModelConfig& config);

class EncoderLayerImpl : public torch::nn::Module {
 public:
  EncoderLayerImpl(const ModelConfig& config, int64_t levels);
  torch::Tensor forward(const torch::Tensor& query, const EncoderContext& context);

 private:
  // attentions.0, one of them (neither without temporal fusion).
  TemporalMamba temporal{nullptr};
  TemporalSelfAttention temporal_self_attention{nullptr};
  SpatialCrossAttention spatial{nullptr};  // attentions.1
  bool sca_query_pos_;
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
