// The detection head's transformer decoder (BEVFormer's DetectionTransformerDecoder with
// iterative box refinement), with MambaBEV's query interaction: object queries interact through
// a Mamba2 block (or, for the BEVFormer baseline, multi-head self-attention), then read the BEV
// map with deformable cross-attention.
//
// Module tree (the parent registers DetrDecoder as `pts_bbox_head.transformer.decoder`):
//   layers.N.attentions.0   query interaction, one of
//       kSelfAttention: QuerySelfAttention, mmcv's MultiheadAttention layout:
//           attn.in_proj_weight [3C, C], attn.in_proj_bias [3C], attn.out_proj.{weight,bias}
//           (BEVFormer checkpoints load by key)
//       kMamba: QueryMamba, the Mamba2 block one level down, mirroring the `attn` child above:
//           mamba.in_proj.weight, mamba.conv1d.{weight,bias}, mamba.dt_bias, mamba.A_log,
//           mamba.D, mamba.norm.weight, mamba.out_proj.weight
//   layers.N.attentions.1   CustomMSDeformableAttention: sampling_offsets, attention_weights,
//                           value_proj, output_proj (each .weight, .bias)
//   layers.N.ffns.0.layers.0.0  Linear(C, ffn_dims) (then ReLU, Dropout)
//   layers.N.ffns.0.layers.1    Linear(ffn_dims, C) (then Dropout)
//   layers.N.norms.{0,1,2}      LayerNorm(C)
// Every sub-block is residual; operation order per layer: interaction -> norms.0 ->
// cross-attention -> norms.1 -> FFN -> norms.2.
//
// BEV map layout (model/mambabev.h): bev [B, bev_h * bev_w, C], index iy * bev_w + ix; a
// normalised reference point (x, y) samples column x * bev_w and row y * bev_h (pixel units,
// cell centres at (ix + 0.5) / bev_w, (iy + 0.5) / bev_h).
//
// Threading: module instances are used by one thread at a time; no state between calls.
#pragma once

#include <torch/torch.h>

#include "model/core/config.h"
#include "model/core/feed_forward.h"
#include "model/mamba2/mamba2.h"

namespace mambabev {

// BEVFormer's decoder cross-attention: single-level multi-scale deformable attention over the
// BEV map. Offsets and weights come from query + query_pos; the value is value_proj(bev).
//   out = query + dropout(output_proj(sum_p w_hp * bilinear(value_h, ref + offset_hp / (W, H))))
// with w softmax-normalised over the points of each head. Zeros outside the map.
// Init (Deformable DETR): sampling_offsets weight 0 and bias = the directional grid (head h
// points at angle 2*pi*h/heads, scaled so max(|x|, |y|) = 1, point p at distance p + 1 cells);
// attention_weights all 0; value_proj and output_proj xavier-uniform with zero bias.
class CustomMSDeformableAttentionImpl : public torch::nn::Module {
 public:
  static constexpr int64_t kLevels = 1;

  CustomMSDeformableAttentionImpl(int64_t embed_dims, int64_t num_heads, int64_t num_points,
                                  double dropout);

  // query, query_pos [B, Q, C]; bev [B, bev_h * bev_w, C]; reference_xy [B, Q, 2] normalised
  // (x -> width, y -> height). Returns [B, Q, C] (residual included).
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& query_pos,
                        const torch::Tensor& bev, int64_t bev_h, int64_t bev_w,
                        const torch::Tensor& reference_xy);

  // Restores the initialisation described above.
  void ResetParameters();

  torch::nn::Linear sampling_offsets{nullptr}, attention_weights{nullptr};
  torch::nn::Linear value_proj{nullptr}, output_proj{nullptr};
  torch::nn::Dropout dropout{nullptr};

 private:
  int64_t embed_dims_, num_heads_, num_points_;
};
TORCH_MODULE(CustomMSDeformableAttention);

// BEVFormer's query self-attention (mmcv MultiheadAttention):
//   q = k = query + query_pos, v = query;  out = query + dropout(MHA(q, k, v)).
// Attention-probability dropout and output dropout both use `dropout`.
class QuerySelfAttentionImpl : public torch::nn::Module {
 public:
  QuerySelfAttentionImpl(int64_t embed_dims, int64_t num_heads, double dropout);
  // query, query_pos [B, Q, C] -> [B, Q, C].
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& query_pos);

  torch::nn::MultiheadAttention attn{nullptr};
  torch::nn::Dropout dropout{nullptr};
};
TORCH_MODULE(QuerySelfAttention);

// MambaBEV's query interaction: one Mamba2 pass over the queries in index order (causal along
// the query index), out = query + dropout(mamba(query + query_pos)).
class QueryMambaImpl : public torch::nn::Module {
 public:
  QueryMambaImpl(int64_t embed_dims, const Mamba2Config& config, double dropout);
  // query, query_pos [B, Q, C] -> [B, Q, C].
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& query_pos);

  Mamba2 mamba{nullptr};
  torch::nn::Dropout dropout{nullptr};
};
TORCH_MODULE(QueryMamba);

// One decoder layer built from config (embed_dims, ffn_dims, decoder_heads, decoder_points,
// dropout, query_interaction, mamba). Exactly one of self_attn / query_mamba is non-null,
// per config.query_interaction; it is registered as attentions.0. Initialisation as BEVFormer's
// transformer.init_weights: FFN and self-attention weight matrices xavier-uniform, the
// cross-attention as above; the Mamba2 block keeps its own (published) initialisation.
class DecoderLayerImpl : public torch::nn::Module {
 public:
  explicit DecoderLayerImpl(const ModelConfig& config);

  // query, query_pos [B, Q, C]; bev [B, bev_h * bev_w, C]; reference_xy [B, Q, 2] in (0, 1).
  // Returns the layer output [B, Q, C].
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& query_pos,
                        const torch::Tensor& bev, int64_t bev_h, int64_t bev_w,
                        const torch::Tensor& reference_xy);

  torch::nn::ModuleList attentions, ffns, norms;
  QuerySelfAttention self_attn{nullptr};
  QueryMamba query_mamba{nullptr};
  CustomMSDeformableAttention cross_attn{nullptr};
  FeedForward ffn{nullptr};
};
TORCH_MODULE(DecoderLayer);

struct DecoderOutput {
  torch::Tensor hidden_states;  // [L, B, Q, C]: output of each layer
  // [L, B, Q, 3] in (0, 1): the reference each layer was given. references[0] is the input
  // reference_points (gradient kept, as in BEVFormer); references[l] for l > 0 is the refined
  // reference after layer l - 1, detached. These are the references the head's box codes use:
  // box_codes[l] = BoxCodesFromBranch(reg_outputs[l], references[l], pc_range).
  torch::Tensor references;
  // [L, B, Q, 10]: raw reg_branches[l](hidden_states[l]), differentiable, the same values and
  // graph as recomputing the branch in the head.
  torch::Tensor reg_outputs;
};

// L = config.decoder_layers layers, registered as layers.0 .. layers.{L-1}.
class DetrDecoderImpl : public torch::nn::Module {
 public:
  explicit DetrDecoderImpl(const ModelConfig& config);

  // query (content), query_pos [B, Q, C]; bev [B, bev_h * bev_w, C]; reference_points
  // [B, Q, 3] in (0, 1); reg_branches: L Sequentials (MakeRegBranches), owned by the caller.
  // Layer l samples at references[l][..., 0:2]; after it, tmp = reg_branches[l](output) and
  // the next reference is RefineReference(tmp, reference), detached.
  // Throws c10::Error naming the argument when a shape does not match.
  DecoderOutput forward(const torch::Tensor& query, const torch::Tensor& query_pos,
                        const torch::Tensor& bev, int64_t bev_h, int64_t bev_w,
                        const torch::Tensor& reference_points,
                        const torch::nn::ModuleList& reg_branches);

  int64_t num_layers() const { return static_cast<int64_t>(layers->size()); }

  torch::nn::ModuleList layers;
};
TORCH_MODULE(DetrDecoder);

}  // namespace mambabev
