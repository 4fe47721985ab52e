// Training losses of the motion and planning heads (model/head/motion_head.h, planning_head.h),
// VAD's: projects/mmdet3d_plugin/VAD/VAD_head.py (loss_single, get_best_fut_preds,
// get_traj_cls_target, loss_planning) with the weights of projects/configs/VAD/VAD_base_e2e.py
// (loss_traj L1 0.2, loss_traj_cls sigmoid focal gamma 2 alpha 0.25 weight 0.2, loss_plan_reg
// L1 1.0), hustvl/VAD.
//
// Agents (TrainingAgentIndex): both heads read, per sample, every query matched to a box by the
// last decoder layer's assignment, then the highest-scoring other queries, up to the
// config.motion_agents() agents they read when served (more only when more boxes are matched).
// The agent set thus looks like the served one (the top-scoring queries) and always holds the
// queries the motion loss supervises; with motion_agents() == num_queries (small-e2e) it is every
// query, as in VAD, whose heads read all queries.
//
// Frames and units: x, y in the current ego frame, metres; steps kFutureStepS apart. A
// trajectory's per-step offsets are its positions minus the previous ones (the first minus 0):
// VAD regresses and compares those (its targets are per-step offsets,
// tools/data_converter/vad_nuscenes_converter.py).
//
// Motion, over the B samples' agents; N = max(1, matched agents in the batch):
//   target of a matched agent: its box's future minus the box's centre (detection_targets.h);
//     the head predicts offsets from its own, predicted, box centre, and these are compared with
//     the ground truth's offsets from the ground-truth centre, as VAD does, so a box error does
//     not move the trajectory loss (the box losses own the centre);
//   winner (winner takes all): the mode whose position at the agent's last valid step is nearest
//     (L2) the target's; VAD compares the final step (dist[..., -1]), which is the last valid step
//     whenever the whole future is valid; with a shorter future VAD's masked distances are all 0
//     and it picks mode 0, here the last step that exists decides;
//   traj = traj_weight * sum over matched agents, their valid steps and x, y of
//          |winner's per-step offset - target's per-step offset| / N
//   mode = mode_weight * sum over agents and modes of SigmoidFocalLoss(logit, one-hot winner) / N
//          where unmatched agents have no positive mode (VAD's background label) and matched agents
//          without a valid step are left out (VAD labels them mode 0 from all-zero distances).
// Planning, over the B samples; the frame's command picks one of the kDrivingCommands
// trajectories:
//   plan = plan_weight * sum over samples, valid steps and x, y of
//          |commanded per-step offset - ego's per-step offset| / (B * kDrivingCommands * T * 2)
//   (mmdet's L1Loss mean over VAD's whole [B, commands, T, 2] weighted tensor). VAD's collision,
//   map-boundary and map-direction planning losses need a vectorised map and are not computed.
//
// Threading: pure functions; the returned scalars keep the autograd graph of the inputs.
#pragma once

#include <torch/torch.h>

#include <vector>

#include "train/detection_targets.h"
#include "train/hungarian_matcher.h"

namespace mambabev {

struct EndToEndLossOptions {
  double traj_weight = 0.2;  // loss_traj
  double mode_weight = 0.2;  // loss_traj_cls
  double focal_alpha = 0.25;
  double focal_gamma = 2.0;
  double plan_weight = 1.0;  // loss_plan_reg
};

// The agents' query indices [B, A] int64 on cls_logits' device: per sample the matched queries
// (assignments[b], in its order), then the others by descending max-over-classes logit (ties: lower
// query first). A = max(count, the largest number of matched queries); cls_logits [B, Q, K]
// (the last decoder layer's); A <= Q.
torch::Tensor TrainingAgentIndex(const torch::Tensor& cls_logits,
                                 const std::vector<Assignment>& assignments, int64_t count);

// What the motion loss compares each agent with.
struct AgentTargets {
  torch::Tensor future;   // [B, A, T, 2] float32: the matched box's future minus its centre; else 0
  torch::Tensor valid;    // [B, A, T] bool: false for unmatched agents
  torch::Tensor matched;  // [B, A] bool
};

// agent_index [B, A] (TrainingAgentIndex's), assignments and targets one per sample; on
// agent_index's device.
AgentTargets MakeAgentTargets(const torch::Tensor& agent_index,
                              const std::vector<Assignment>& assignments,
                              const std::vector<DetectionTargets>& targets);

struct MotionLoss {
  torch::Tensor traj;    // scalar, weighted and normalised as above
  torch::Tensor mode;    // scalar
  torch::Tensor winner;  // [B, A] int64: the supervised mode; -1 for agents without a target step
};

// positions [B, A, M, T, 2] (MotionOutput's: offsets from the agent's centre), mode_logits
// [B, A, M], targets for the same agents.
MotionLoss ComputeMotionLoss(const torch::Tensor& positions, const torch::Tensor& mode_logits,
                             const AgentTargets& targets, const EndToEndLossOptions& options);

// plan [B, kDrivingCommands, T, 2] (PlanningHeadImpl's positions), targets one per sample.
torch::Tensor ComputePlanningLoss(const torch::Tensor& plan, const std::vector<PlanningTarget>& targets,
                                  const EndToEndLossOptions& options);

}  // namespace mambabev
