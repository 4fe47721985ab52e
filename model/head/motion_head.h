// Motion forecasting head (VAD's motion decoder, with the BEV map in place of VAD's vectorised
// map): every agent token becomes `motion_modes` mode queries that interact with the other agents
// of the same mode, read the BEV map around the agent, and regress `future_steps` per-step x, y
// offsets (summed into positions relative to the agent's box centre) and a score per mode.
//
// Module tree (the parent registers it as `pts_bbox_head.motion_head`):
//   mode_embedding           Embedding(modes, C): added to the agent feature, one per mode
//   pos_mlp.{0,2}            Linear(2, C), ReLU, Linear(C, C) on the normalised agent centre
//   agent_interaction.attn   multi-head self-attention over the agents of one mode
//                            (q = k = query + pos, v = query; residual), then norms.0
//   bev_attention            deformable attention on the BEV map at the agent centre
//                            (residual), then norms.1
//   ffn.{0,3}                Linear(C, ffn_dims), ReLU, Dropout, Linear(ffn_dims, C) (residual),
//                            then norms.2
//   traj_branch.{0,2,4}      Linear(C, C), ReLU, Linear(C, C), ReLU, Linear(C, 2 * steps)
//   score_branch.{0,2}       Linear(C, C), ReLU, Linear(C, 1)
//
// Units and frames: positions in metres in the current ego frame (x forward, y left), at
// future_step_s, 2 * future_step_s, ... after the frame. Threading: one forward at a time.
#pragma once

#include <torch/torch.h>

#include "model/core/config.h"
#include "model/head/agents.h"
#include "model/head/detr_decoder.h"

namespace mambabev {

struct MotionOutput {
  // [B, A, modes, steps, 2]: cumulative sums of the predicted per-step offsets, i.e. each future
  // position minus the agent's current box centre (metres).
  torch::Tensor positions;
  torch::Tensor mode_logits;  // [B, A, modes]: softmax over modes gives the mode probabilities
};

class MotionHeadImpl : public torch::nn::Module {
 public:
  explicit MotionHeadImpl(const ModelConfig& config);

  // agents from SelectAgents / GatherAgents; bev [B, bev_h * bev_w, C].
  MotionOutput forward(const Agents& agents, const torch::Tensor& bev);

  torch::nn::Embedding mode_embedding{nullptr};
  torch::nn::Sequential pos_mlp{nullptr}, ffn{nullptr}, traj_branch{nullptr}, score_branch{nullptr};
  QuerySelfAttention agent_interaction{nullptr};
  CustomMSDeformableAttention bev_attention{nullptr};
  torch::nn::ModuleList norms{nullptr};

 private:
  ModelConfig config_;
};
TORCH_MODULE(MotionHead);

// Linear(2, C), ReLU, Linear(C, C): the positional embedding of a normalised BEV position.
torch::nn::Sequential MakeBevPositionMlp(int64_t embed_dims);
// Linear(C, C), ReLU, ..., Linear(C, out): `hidden` hidden layers.
torch::nn::Sequential MakeMlp(int64_t in_dims, int64_t embed_dims, int64_t out_dims, int hidden);
// Linear(C, ffn_dims), ReLU, Dropout, Linear(ffn_dims, C) (no residual).
torch::nn::Sequential MakeFfn(int64_t embed_dims, int64_t ffn_dims, double dropout);

}  // namespace mambabev
