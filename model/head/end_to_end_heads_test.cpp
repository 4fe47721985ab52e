#include <gtest/gtest.h>

#include "model/head/agents.h"
#include "model/head/motion_head.h"
#include "model/head/planning_head.h"

namespace mambabev {
namespace {

ModelConfig HeadConfig() {
  ModelConfig c = Preset("small-e2e");
  c.dropout = 0.0f;
  return c;
}

Agents RandomAgents(const ModelConfig& c, int64_t b, int64_t a) {
  Agents agents;
  agents.query_index = torch::arange(a).repeat({b, 1});
  agents.features = torch::randn({b, a, c.embed_dims});
  agents.centres = torch::rand({b, a, 2}) * 80.0 - 40.0;
  return agents;
}

TEST(AgentsTest, SelectAgentsTakesTheTopMaxClassScoresInOrder) {
  // 4 queries, 2 classes: max logits 0.5, 3.0, -1.0, 2.0 -> order 1, 3, 0.
  const torch::Tensor logits = torch::tensor({{0.5f, -2.0f}, {1.0f, 3.0f}, {-1.0f, -4.0f}, {2.0f, 0.0f}}).unsqueeze(0);
  torch::Tensor codes = torch::zeros({1, 4, 10});
  for (int q = 0; q < 4; ++q) {
    codes[0][q][0] = 10.0f * q;
    codes[0][q][1] = -1.0f * q;
  }
  const torch::Tensor features = torch::arange(4 * 3, torch::kFloat32).view({1, 4, 3});
  const Agents agents = SelectAgents(logits, codes, features, 3);
  EXPECT_TRUE(torch::equal(agents.query_index, torch::tensor({{1, 3, 0}}, torch::kInt64)));
  EXPECT_TRUE(torch::equal(agents.features[0][1], features[0][3]));
  EXPECT_TRUE(torch::equal(agents.centres[0][0], torch::tensor({10.0f, -1.0f})));
  EXPECT_THROW(SelectAgents(logits, codes, features, 5), c10::Error);
}

TEST(AgentsTest, NormalisedBevXyMapsTheRangeOntoTheUnitSquareAndClamps) {
  const std::array<float, 6> range = {-50.0f, -20.0f, -5.0f, 50.0f, 20.0f, 3.0f};
  const torch::Tensor xy = NormalisedBevXy(torch::tensor({{0.0f, 0.0f}, {25.0f, -10.0f}, {99.0f, -99.0f}}), range);
  EXPECT_TRUE(torch::allclose(xy, torch::tensor({{0.5f, 0.5f}, {0.75f, 0.25f}, {1.0f, 0.0f}})));
}

TEST(MotionHeadTest, ShapesAndPerStepOffsetsAccumulateIntoPositions) {
  const ModelConfig c = HeadConfig();
  torch::manual_seed(1);
  MotionHead head(c);
  head->eval();
  // Make the trajectory branch output constant per-step offsets (1, -0.5) * (step + 1).
  auto last = std::dynamic_pointer_cast<torch::nn::LinearImpl>(head->traj_branch->ptr(head->traj_branch->size() - 1));
  ASSERT_TRUE(last);
  torch::Tensor bias = torch::zeros({c.future_steps, 2});
  for (int64_t t = 0; t < c.future_steps; ++t) {
    bias[t][0] = static_cast<float>(t + 1);
    bias[t][1] = -0.5f * static_cast<float>(t + 1);
  }
  {
    torch::NoGradGuard no_grad;
    last->weight.zero_();
    last->bias.copy_(bias.flatten());
  }
  torch::NoGradGuard no_grad;
  const MotionOutput out = head->forward(RandomAgents(c, 2, 7), torch::randn({2, c.bev_h * c.bev_w, c.embed_dims}));
  ASSERT_EQ(out.positions.sizes(), (std::vector<int64_t>{2, 7, c.motion_modes, c.future_steps, 2}));
  ASSERT_EQ(out.mode_logits.sizes(), (std::vector<int64_t>{2, 7, c.motion_modes}));
  // Position at step t = sum_{s<=t} (s + 1) * (1, -0.5) = (t + 1)(t + 2) / 2 * (1, -0.5).
  for (int64_t t = 0; t < c.future_steps; ++t) {
    const float k = static_cast<float>((t + 1) * (t + 2)) / 2.0f;
    EXPECT_TRUE(torch::allclose(out.positions.select(3, t), torch::tensor({k, -0.5f * k}).expand({2, 7, c.motion_modes, 2})))
        << "step " << t;
  }
  EXPECT_TRUE(torch::isfinite(out.mode_logits).all().item<bool>());
}

TEST(MotionHeadTest, ModesDifferAndAgentsOfOneSampleDoNotLeakIntoAnother) {
  const ModelConfig c = HeadConfig();
  torch::manual_seed(2);
  MotionHead head(c);
  head->eval();
  torch::NoGradGuard no_grad;
  const Agents agents = RandomAgents(c, 2, 5);
  const torch::Tensor bev = torch::randn({2, c.bev_h * c.bev_w, c.embed_dims});
  const MotionOutput both = head->forward(agents, bev);
  EXPECT_GT((both.positions.select(2, 0) - both.positions.select(2, 1)).abs().max().item<float>(), 1e-4);
  Agents first{agents.query_index.narrow(0, 0, 1), agents.features.narrow(0, 0, 1), agents.centres.narrow(0, 0, 1)};
  const MotionOutput alone = head->forward(first, bev.narrow(0, 0, 1));
  EXPECT_TRUE(torch::allclose(alone.positions[0], both.positions[0], 1e-5, 1e-5));
}

TEST(PlanningHeadTest, OneTrajectoryPerCommandWithAccumulatedOffsets) {
  const ModelConfig c = HeadConfig();
  torch::manual_seed(3);
  PlanningHead head(c);
  head->eval();
  auto last = std::dynamic_pointer_cast<torch::nn::LinearImpl>(head->plan_branch->ptr(head->plan_branch->size() - 1));
  ASSERT_TRUE(last);
  // Command k moves (k + 1) m forward per step.
  torch::Tensor bias = torch::zeros({kDrivingCommands, c.future_steps, 2});
  for (int64_t k = 0; k < kDrivingCommands; ++k) bias.select(0, k).select(1, 0).fill_(static_cast<float>(k + 1));
  {
    torch::NoGradGuard no_grad;
    last->weight.zero_();
    last->bias.copy_(bias.flatten());
  }
  torch::NoGradGuard no_grad;
  const torch::Tensor plan = head->forward(RandomAgents(c, 2, 4), torch::randn({2, c.bev_h * c.bev_w, c.embed_dims}),
                                           torch::randn({2, 18}));
  ASSERT_EQ(plan.sizes(), (std::vector<int64_t>{2, kDrivingCommands, c.future_steps, 2}));
  for (int64_t k = 0; k < kDrivingCommands; ++k)
    for (int64_t t = 0; t < c.future_steps; ++t) {
      EXPECT_FLOAT_EQ(plan[1][k][t][0].item<float>(), static_cast<float>((k + 1) * (t + 1)));
      EXPECT_FLOAT_EQ(plan[1][k][t][1].item<float>(), 0.0f);
    }
}

TEST(PlanningHeadTest, TheEgoStateAndTheAgentsChangeThePlan) {
  const ModelConfig c = HeadConfig();
  torch::manual_seed(4);
  PlanningHead head(c);
  head->eval();
  torch::NoGradGuard no_grad;
  const Agents agents = RandomAgents(c, 1, 4);
  const torch::Tensor bev = torch::randn({1, c.bev_h * c.bev_w, c.embed_dims});
  torch::Tensor can = torch::zeros({1, 18});
  const torch::Tensor still = head->forward(agents, bev, can);
  can[0][13] = 8.0f;  // 8 m/s forward
  EXPECT_GT((head->forward(agents, bev, can) - still).abs().max().item<float>(), 1e-4);
  can[0][13] = 0.0f;
  can[0][0] = 5.0f;  // not part of the ego state: translation delta
  EXPECT_TRUE(torch::allclose(head->forward(agents, bev, can), still));
  Agents moved = agents;
  moved.features = agents.features + 1.0;
  EXPECT_GT((head->forward(moved, bev, torch::zeros({1, 18})) - still).abs().max().item<float>(), 1e-4);
}

}  // namespace
}  // namespace mambabev
