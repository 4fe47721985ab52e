#include "train/end_to_end_loss.h"

#include <gtest/gtest.h>

#include <cmath>

#include "model/core/config.h"

namespace mambabev {
namespace {

// One sample with one box whose future (relative to its centre) is (1, 0), (2, 0); `valid` steps.
DetectionTargets OneBox(int valid) {
  DetectionTargets t;
  t.labels = torch::tensor({0}, torch::kInt64);
  t.codes = torch::zeros({1, 10});
  t.future = torch::zeros({1, 2, 2});
  t.future[0][0][0] = 1.0f;
  t.future[0][1][0] = 2.0f;
  t.future_valid = torch::arange(2).lt(valid).view({1, 2});
  return t;
}

Assignment Match(std::vector<int64_t> queries, std::vector<int64_t> boxes) {
  return Assignment{torch::tensor(queries, torch::kInt64), torch::tensor(boxes, torch::kInt64)};
}

// Two modes over two steps for one agent. Mode 0: (1, 0), (2, 1): right at step 0, 1 m off at the
// end (average 0.5 m). Mode 1: (1.8, 0), (2.8, 0): 0.8 m off at both steps (average 0.8 m). VAD's
// final-displacement rule picks mode 1, an average-displacement rule would pick mode 0.
torch::Tensor TwoModes() {
  return torch::tensor({1.0f, 0.0f, 2.0f, 1.0f, 1.8f, 0.0f, 2.8f, 0.0f}).view({1, 1, 2, 2, 2});
}

TEST(TrainingAgentIndexTest, MatchedQueriesFirstThenTheTopScoringOthers) {
  // Max-over-classes logits per query: 0.1, 3, -1, 2, 5.
  const torch::Tensor logits =
      torch::tensor({0.1f, -9.f, 3.f, 0.f, -1.f, -2.f, 2.f, 1.f, 5.f, 4.f}).view({1, 5, 2});
  EXPECT_TRUE(torch::equal(TrainingAgentIndex(logits, {Match({2, 0}, {1, 0})}, 3),
                           torch::tensor({{2, 0, 4}}, torch::kInt64)));
  // More matched queries than the agent count: all of them.
  EXPECT_TRUE(torch::equal(TrainingAgentIndex(logits, {Match({0, 1, 2}, {0, 1, 2})}, 2),
                           torch::tensor({{0, 1, 2}}, torch::kInt64)));
  EXPECT_THROW(TrainingAgentIndex(logits, {Match({}, {})}, 6), c10::Error);
}

TEST(MotionLossTest, WinnerIsTheNearestAtTheLastStepAndLossesMatchHandComputation) {
  const torch::Tensor index = torch::tensor({{0}}, torch::kInt64);
  const AgentTargets targets = MakeAgentTargets(index, {Match({0}, {0})}, {OneBox(2)});
  const torch::Tensor logits = torch::zeros({1, 1, 2});
  const MotionLoss loss = ComputeMotionLoss(TwoModes(), logits, targets, EndToEndLossOptions{});
  EXPECT_EQ(loss.winner.item<int64_t>(), 1);
  // Mode 1's per-step offsets (1.8, 0), (1, 0) against (1, 0), (1, 0): L1 0.8; weight 0.2, N 1.
  EXPECT_NEAR(loss.traj.item<double>(), 0.2 * 0.8, 1e-6);
  // p = 0.5 for both modes: positive alpha (1-p)^2 ln 2 + negative (1-alpha) p^2 ln 2 = 0.25 ln 2.
  EXPECT_NEAR(loss.mode.item<double>(), 0.2 * 0.25 * std::log(2.0), 1e-6);
}

TEST(MotionLossTest, InvalidStepsAreIgnored) {
  const torch::Tensor index = torch::tensor({{0}}, torch::kInt64);
  const AgentTargets targets = MakeAgentTargets(index, {Match({0}, {0})}, {OneBox(1)});
  torch::Tensor positions = TwoModes();
  const MotionLoss loss = ComputeMotionLoss(positions, torch::zeros({1, 1, 2}), targets, {});
  // Only step 0 counts: mode 0 is exact there, so it wins and costs nothing.
  EXPECT_EQ(loss.winner.item<int64_t>(), 0);
  EXPECT_NEAR(loss.traj.item<double>(), 0.0, 1e-7);
  positions.select(3, 1).fill_(1000.0f);  // the invalid step, every mode
  const MotionLoss moved = ComputeMotionLoss(positions, torch::zeros({1, 1, 2}), targets, {});
  EXPECT_EQ(moved.winner.item<int64_t>(), 0);
  EXPECT_EQ(moved.traj.item<double>(), loss.traj.item<double>());
  EXPECT_EQ(moved.mode.item<double>(), loss.mode.item<double>());
}

TEST(MotionLossTest, UnmatchedAgentsAreNegativesAndAgentsWithoutAFutureAreLeftOut) {
  // Agents: query 0 matched to a box without a future, query 1 unmatched.
  const torch::Tensor index = torch::tensor({{0, 1}}, torch::kInt64);
  const AgentTargets targets = MakeAgentTargets(index, {Match({0}, {0})}, {OneBox(0)});
  EXPECT_TRUE(torch::equal(targets.matched, torch::tensor({{true, false}})));
  const torch::Tensor positions = torch::cat({TwoModes(), TwoModes()}, 1);
  const MotionLoss loss = ComputeMotionLoss(positions, torch::zeros({1, 2, 2}), targets, {});
  EXPECT_TRUE(torch::equal(loss.winner, torch::tensor({{-1, -1}}, torch::kInt64)));
  EXPECT_EQ(loss.traj.item<double>(), 0.0);
  // The unmatched agent alone: two negatives at p = 0.5, (1-alpha) p^2 ln 2 each; N = 1.
  EXPECT_NEAR(loss.mode.item<double>(), 0.2 * 2 * 0.75 * 0.25 * std::log(2.0), 1e-6);
}

TEST(PlanningLossTest, TheCommandPicksTheSupervisedTrajectory) {
  PlanningTarget target;
  target.future = torch::tensor({1.0f, 0.0f, 2.0f, 0.0f}).view({2, 2});
  target.valid = torch::tensor({true, true});
  // Turn right follows the ground truth; turn left drifts 1 m per step to the left; go straight
  // is 3 m behind at both steps.
  torch::Tensor plan = torch::tensor({1.f, 0.f, 2.f, 0.f, 1.f, 1.f, 2.f, 2.f, -2.f, 0.f, -1.f, 0.f})
                           .view({1, kDrivingCommands, 2, 2})
                           .requires_grad_();
  const auto loss_for = [&](int64_t command) {
    target.command = command;
    return ComputePlanningLoss(plan, {target}, EndToEndLossOptions{});
  };
  EXPECT_NEAR(loss_for(0).item<double>(), 0.0, 1e-7);
  // Per-step offsets (1, 1), (1, 1) against (1, 0), (1, 0): L1 2 over 1 * 3 * 2 * 2 elements.
  EXPECT_NEAR(loss_for(1).item<double>(), 2.0 / 12.0, 1e-6);
  // (-2, 0), (1, 0) against (1, 0), (1, 0): L1 3.
  const torch::Tensor straight = loss_for(2);
  EXPECT_NEAR(straight.item<double>(), 3.0 / 12.0, 1e-6);
  straight.backward();
  const torch::Tensor grad = plan.grad().abs().sum({2, 3}).flatten();
  EXPECT_EQ(grad[0].item<float>(), 0.0f);
  EXPECT_EQ(grad[1].item<float>(), 0.0f);
  EXPECT_GT(grad[2].item<float>(), 0.0f);

  target.valid = torch::tensor({true, false});  // only step 0: (-2, 0) against (1, 0)
  EXPECT_NEAR(loss_for(2).item<double>(), 3.0 / 12.0, 1e-6);
  target.valid = torch::tensor({false, false});
  EXPECT_EQ(loss_for(2).item<double>(), 0.0);
}

}  // namespace
}  // namespace mambabev
