// Planning head (VAD's ego query, with the BEV map in place of VAD's vectorised map): one learned
// ego query, plus an embedding of the ego state, attends to the agent tokens and to the BEV map
// around the ego vehicle, and regresses one trajectory of `future_steps` x, y offsets per driving
// command (summed into positions). The frame's command selects which trajectory is followed.
//
// Ego state: acceleration (m/s^2), rotation rate (rad/s) and velocity (m/s), each x, y, z in the
// ego frame, taken from the CAN vector (model/core/ego_motion.h, entries 7..15).
//
// Module tree (the parent registers it as `pts_bbox_head.planning_head`):
//   ego_query                 Embedding(1, C)
//   ego_state_mlp.{0,2}       Linear(9, C), ReLU, Linear(C, C)
//   agent_pos_mlp.{0,2}       Linear(2, C), ReLU, Linear(C, C) on the normalised agent centre
//   agent_attention           multi-head cross-attention: q = ego, k = agent + pos, v = agent
//                             (residual), then norms.0
//   bev_attention             deformable attention on the BEV map at the ego position (residual),
//                             then norms.1
//   plan_branch.{0,2}         Linear(2C, C), ReLU, Linear(C, 3 * steps * 2) on [ego, ego state]
//
// Output: metres in the current ego frame, at future_step_s, 2 * future_step_s, ...; commands in
// kDrivingCommands order (turn right, turn left, go straight). Threading: one forward at a time.
#pragma once

#include <torch/torch.h>

#include "model/core/config.h"
#include "model/head/agents.h"
#include "model/head/detr_decoder.h"

namespace mambabev {

// CAN vector entries the planning head reads as the ego state (ego_motion.h's layout).
inline constexpr int64_t kEgoStateOffset = 7;
inline constexpr int64_t kEgoStateDims = 9;

class PlanningHeadImpl : public torch::nn::Module {
 public:
  explicit PlanningHeadImpl(const ModelConfig& config);

  // agents [B, A, ...]; bev [B, bev_h * bev_w, C]; can_bus [B, 18].
  // Returns [B, kDrivingCommands, future_steps, 2]: ego positions (cumulative offsets), metres.
  torch::Tensor forward(const Agents& agents, const torch::Tensor& bev, const torch::Tensor& can_bus);

  torch::nn::Embedding ego_query{nullptr};
  torch::nn::Sequential ego_state_mlp{nullptr}, agent_pos_mlp{nullptr}, plan_branch{nullptr};
  torch::nn::MultiheadAttention agent_attention{nullptr};
  CustomMSDeformableAttention bev_attention{nullptr};
  torch::nn::ModuleList norms{nullptr};
  torch::nn::Dropout dropout{nullptr};

 private:
  ModelConfig config_;
};
TORCH_MODULE(PlanningHead);

}  // namespace mambabev
