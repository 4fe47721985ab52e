#include "train/end_to_end_loss.h"

#include <algorithm>

#include "model/core/config.h"
#include "train/detection_loss.h"

namespace mambabev {
namespace {

// Per-step offsets of positions [..., T, 2]: p_t - p_{t-1}, p_{-1} = 0.
torch::Tensor StepOffsets(const torch::Tensor& positions) {
  const int64_t t = positions.size(-2);
  return positions - torch::cat({torch::zeros_like(positions.narrow(-2, 0, 1)),
                                 positions.narrow(-2, 0, t - 1)},
                                -2);
}

}  // namespace

torch::Tensor TrainingAgentIndex(const torch::Tensor& cls_logits,
                                 const std::vector<Assignment>& assignments, int64_t count) {
  TORCH_CHECK(cls_logits.dim() == 3 && cls_logits.size(0) == static_cast<int64_t>(assignments.size()),
              "cls_logits must be [B, Q, K] with one assignment per sample");
  const int64_t b = cls_logits.size(0), q = cls_logits.size(1);
  int64_t a = count;
  for (const Assignment& s : assignments) a = std::max(a, s.query_index.numel());
  TORCH_CHECK(a >= 1 && a <= q, "agent count must be in [1, ", q, "]; was ", a);

  const torch::Tensor scores = std::get<0>(cls_logits.detach().to(torch::kCPU, torch::kFloat32).max(-1));
  const torch::Tensor order = std::get<1>(scores.sort(/*stable=*/true, /*dim=*/1, /*descending=*/true));
  torch::Tensor index = torch::empty({b, a}, torch::kInt64);
  auto out = index.accessor<int64_t, 2>();
  auto ranked = order.accessor<int64_t, 2>();
  for (int64_t s = 0; s < b; ++s) {
    const torch::Tensor matched = assignments[static_cast<size_t>(s)].query_index.to(torch::kCPU);
    std::vector<bool> taken(static_cast<size_t>(q), false);
    int64_t n = 0;
    for (int64_t i = 0; i < matched.numel(); ++i) {
      const int64_t query = matched[i].item<int64_t>();
      taken[static_cast<size_t>(query)] = true;
      out[s][n++] = query;
    }
    for (int64_t r = 0; r < q && n < a; ++r) {
      if (!taken[static_cast<size_t>(ranked[s][r])]) out[s][n++] = ranked[s][r];
    }
  }
  return index.to(cls_logits.device());
}

AgentTargets MakeAgentTargets(const torch::Tensor& agent_index,
                              const std::vector<Assignment>& assignments,
                              const std::vector<DetectionTargets>& targets) {
  TORCH_CHECK(agent_index.dim() == 2 && agent_index.size(0) == static_cast<int64_t>(targets.size()) &&
                  assignments.size() == targets.size(),
              "agent_index must be [B, A] with one assignment and one target set per sample");
  const int64_t b = agent_index.size(0), a = agent_index.size(1);
  const torch::Tensor index = agent_index.to(torch::kCPU);
  std::vector<torch::Tensor> future, valid, matched;
  for (int64_t s = 0; s < b; ++s) {
    const Assignment& assignment = assignments[static_cast<size_t>(s)];
    const DetectionTargets& t = targets[static_cast<size_t>(s)];
    const int64_t steps = t.future.size(1);
    // slot -> target box, for the agents whose query is matched.
    std::vector<int64_t> slots, boxes;
    for (int64_t i = 0; i < assignment.query_index.numel(); ++i) {
      const int64_t query = assignment.query_index[i].item<int64_t>();
      const torch::Tensor slot = index[s].eq(query).nonzero().flatten();
      TORCH_CHECK(slot.numel() == 1, "matched query ", query, " of sample ", s, " is not one agent");
      slots.push_back(slot[0].item<int64_t>());
      boxes.push_back(assignment.target_index[i].item<int64_t>());
    }
    torch::Tensor f = torch::zeros({a, steps, 2}), v = torch::zeros({a, steps}, torch::kBool);
    torch::Tensor m = torch::zeros({a}, torch::kBool);
    if (!slots.empty()) {
      const torch::Tensor slot_t = torch::tensor(slots, torch::kInt64);
      const torch::Tensor box_t = torch::tensor(boxes, torch::kInt64);
      f.index_copy_(0, slot_t, t.future.index_select(0, box_t));
      v.index_copy_(0, slot_t, t.future_valid.index_select(0, box_t));
      m.index_fill_(0, slot_t, true);
    }
    future.push_back(f);
    valid.push_back(v);
    matched.push_back(m);
  }
  const auto device = agent_index.device();
  return AgentTargets{torch::stack(future).to(device), torch::stack(valid).to(device),
                      torch::stack(matched).to(device)};
}

MotionLoss ComputeMotionLoss(const torch::Tensor& positions, const torch::Tensor& mode_logits,
                             const AgentTargets& targets, const EndToEndLossOptions& options) {
  TORCH_CHECK(positions.dim() == 5 && positions.size(-1) == 2, "positions must be [B, A, M, T, 2]");
  const int64_t b = positions.size(0), a = positions.size(1), m = positions.size(2),
                t = positions.size(3);
  TORCH_CHECK(targets.future.sizes() == torch::IntArrayRef({b, a, t, 2}), "targets.future is ",
              targets.future.sizes(), ", positions ", positions.sizes());
  const torch::Tensor target = targets.future.to(positions.scalar_type());
  const torch::Tensor valid = targets.valid;
  const torch::Tensor has_step = valid.any(-1);  // [B, A]

  // Winner: nearest position at the last valid step (valid is a prefix).
  const torch::Tensor last = (valid.sum(-1) - 1).clamp_min(0);  // [B, A]
  const torch::Tensor pred_last =
      positions.detach().gather(3, last.view({b, a, 1, 1, 1}).expand({b, a, m, 1, 2})).squeeze(3);
  const torch::Tensor target_last = target.gather(2, last.view({b, a, 1, 1}).expand({b, a, 1, 2}));
  const torch::Tensor distance = (pred_last - target_last).norm(2, -1);  // [B, A, M]
  const torch::Tensor winner = distance.argmin(-1);                     // first of equals

  const double n = std::max<double>(1.0, static_cast<double>(targets.matched.sum().item<int64_t>()));
  const torch::Tensor best =
      positions.gather(2, winner.view({b, a, 1, 1, 1}).expand({b, a, 1, t, 2})).squeeze(2);
  const torch::Tensor step_weight = valid.unsqueeze(-1).to(positions.scalar_type());
  const torch::Tensor traj = ((StepOffsets(best) - StepOffsets(target)).abs() * step_weight).sum();

  const torch::Tensor one_hot = torch::one_hot(winner, m).to(mode_logits.scalar_type()) *
                                has_step.unsqueeze(-1).to(mode_logits.scalar_type());
  const torch::Tensor agent_weight =
      (has_step | targets.matched.logical_not()).unsqueeze(-1).to(mode_logits.scalar_type());
  const torch::Tensor mode =
      (SigmoidFocalLoss(mode_logits, one_hot, options.focal_alpha, options.focal_gamma) * agent_weight)
          .sum();

  MotionLoss loss;
  loss.traj = options.traj_weight * traj / n;
  loss.mode = options.mode_weight * mode / n;
  loss.winner = winner.masked_fill(has_step.logical_not(), -1);
  return loss;
}

torch::Tensor ComputePlanningLoss(const torch::Tensor& plan, const std::vector<PlanningTarget>& targets,
                                  const EndToEndLossOptions& options) {
  TORCH_CHECK(plan.dim() == 4 && plan.size(0) == static_cast<int64_t>(targets.size()) &&
                  plan.size(1) == kDrivingCommands && plan.size(-1) == 2,
              "plan must be [B, ", kDrivingCommands, ", T, 2] with one target per sample");
  std::vector<torch::Tensor> future, valid;
  std::vector<int64_t> command;
  for (const PlanningTarget& target : targets) {
    future.push_back(target.future);
    valid.push_back(target.valid);
    TORCH_CHECK(target.command >= 0 && target.command < kDrivingCommands, "command ",
                target.command, " is not a planning head trajectory");
    command.push_back(target.command);
  }
  const auto opts = plan.options();
  const int64_t b = plan.size(0), t = plan.size(2);
  const torch::Tensor index = torch::tensor(command, torch::kInt64).to(plan.device());
  const torch::Tensor commanded =
      plan.gather(1, index.view({b, 1, 1, 1}).expand({b, 1, t, 2})).squeeze(1);  // [B, T, 2]
  const torch::Tensor gt = torch::stack(future).to(opts);
  const torch::Tensor weight = torch::stack(valid).unsqueeze(-1).to(opts);
  const torch::Tensor sum = ((StepOffsets(commanded) - StepOffsets(gt)).abs() * weight).sum();
  return options.plan_weight * sum / static_cast<double>(plan.numel());
}

}  // namespace mambabev
