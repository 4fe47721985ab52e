// BEVFormer's temporal self-attention (TSA): deformable self-attention over the BEV queue
// [previous, current] (BEVFormer's num_bev_queue = 2, one level, the H x W grid itself).
//
//   offsets, weights: from cat(previous entry, query + query_pos) (2C channels), per head and
//                     queue entry: `points` offsets (in cells) and a softmax over the points
//   value:            value_proj of each queue entry, sampled bilinearly (zeros outside) at the
//                     reference point + offset / (W, H)
//   output:           query + Dropout(output_proj(mean of the two entries' samples))
//
// The queue BEVFormer's encoder builds: with a previous map, [aligned previous map, the encoder's
// input queries] (the same in every layer); without one, [query, query] (this layer's input).
// Names: attentions.0 of a BEVFormer encoder layer (sampling_offsets, attention_weights,
// value_proj, output_proj), with BEVFormer's shapes and initialisation.
#pragma once

#include <torch/torch.h>

#include "model/core/config.h"

namespace mambabev {

class TemporalSelfAttentionImpl : public torch::nn::Module {
 public:
  explicit TemporalSelfAttentionImpl(const ModelConfig& config);

  // query, query_pos [B, HW, C]; previous, current [B, HW, C]: the queue's entries; reference
  // [B, HW, 2]: each query's sampling centre in both entries, normalised (x, y) in [0, 1] of the
  // grid (BevReferencePoints, shifted under BEVFormer's alignment). Returns [B, HW, C].
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& query_pos,
                        const torch::Tensor& previous, const torch::Tensor& current,
                        const torch::Tensor& reference);

  torch::nn::Linear sampling_offsets{nullptr}, attention_weights{nullptr};
  torch::nn::Linear value_proj{nullptr}, output_proj{nullptr};

 private:
  int64_t embed_dims_, heads_, points_, bev_h_, bev_w_;
  torch::nn::Dropout dropout{nullptr};
};
TORCH_MODULE(TemporalSelfAttention);

}  // namespace mambabev
