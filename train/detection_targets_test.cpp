#include "train/detection_targets.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace mambabev {
namespace {

GroundTruthBox Box(const std::string& name, double x, double y) {
  GroundTruthBox b;
  b.class_name = name;
  b.center_ego = {x, y, 0.8};
  b.size_wlh = {1.9, 4.6, 1.7};
  b.yaw_ego = 0.5;
  b.velocity_ego = {3.0, -1.0};
  return b;
}

TEST(DetectionTargetsTest, BoxCodeIsTheHeadsLayout) {
  const std::array<float, 10> code = BoxCode(Box("car", 10.0, -2.0));
  const std::array<float, 10> expected = {10.0f, -2.0f, std::log(1.9f), std::log(4.6f), 0.8f,
                                          std::log(1.7f), std::sin(0.5f), std::cos(0.5f), 3.0f, -1.0f};
  for (size_t k = 0; k < 10; ++k) EXPECT_NEAR(code[k], expected[k], 1e-6) << k;
}

TEST(DetectionTargetsTest, LabelsFollowTheModelsClassOrder) {
  std::vector<GroundTruthBox> gt;
  gt = {Box("barrier", 1, 1), Box("pedestrian", 2, 2), Box("car", 3, 3)};
  const absl::StatusOr<DetectionTargets> t = MakeDetectionTargets(gt, Preset("small"));
  ASSERT_TRUE(t.ok()) << t.status();
  // Model order: car 0, ..., barrier 5, ..., pedestrian 8 (not the scene format's order).
  EXPECT_EQ(t->labels[0].item<int64_t>(), 5);
  EXPECT_EQ(t->labels[1].item<int64_t>(), 8);
  EXPECT_EQ(t->labels[2].item<int64_t>(), 0);
  EXPECT_EQ(t->codes.sizes(), (std::vector<int64_t>{3, 10}));
}

TEST(DetectionTargetsTest, FiltersRangeAndEmptyBoxesAndZeroesUnknownVelocity) {
  std::vector<GroundTruthBox> gt;
  gt = {Box("car", 51.3, 0.0), Box("car", 0.0, static_cast<double>(-51.2f)), Box("truck", 51.1, -51.1),
              Box("bus", 5.0, 5.0), Box("bicycle", 6.0, 6.0)};
  gt[3].num_lidar_pts = 0;
  gt[3].num_radar_pts = 0;
  gt[4].velocity_ego = {std::numeric_limits<double>::quiet_NaN(),
                              std::numeric_limits<double>::quiet_NaN()};
  TargetCounts counts;
  const absl::StatusOr<DetectionTargets> t = MakeDetectionTargets(gt, Preset("small"), &counts);
  ASSERT_TRUE(t.ok()) << t.status();
  EXPECT_EQ(counts.out_of_range, 2);  // x beyond the range; y exactly on its (float) boundary
  EXPECT_EQ(counts.without_points, 1);
  EXPECT_EQ(counts.unknown_velocity, 1);
  EXPECT_EQ(counts.kept, 2);
  ASSERT_EQ(t->size(), 2);
  EXPECT_EQ(t->labels[0].item<int64_t>(), 1);  // truck
  EXPECT_EQ(t->labels[1].item<int64_t>(), 7);  // bicycle
  EXPECT_EQ(t->codes[1][8].item<float>(), 0.0f);
  EXPECT_EQ(t->codes[1][9].item<float>(), 0.0f);
}

TEST(DetectionTargetsTest, UnknownClassIsAnError) {
  std::vector<GroundTruthBox> gt;
  gt = {Box("car", 1, 1), Box("vehicle.car", 1, 1)};
  const absl::StatusOr<DetectionTargets> t = MakeDetectionTargets(gt, Preset("small"));
  ASSERT_EQ(t.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(t.status().message().find("boxes[1].class_name"), std::string::npos);
}

TEST(DetectionTargetsTest, FuturesAreRelativeToTheBoxCentreWithTheirValidPrefix) {
  GroundTruthBox moving = Box("car", 10.0, -2.0);
  moving.future = FutureTrajectory{};
  moving.future->xy[0] = {11.0, -2.5};
  moving.future->xy[1] = {12.5, -3.0};
  moving.future->valid[0] = moving.future->valid[1] = true;
  const absl::StatusOr<DetectionTargets> t =
      MakeDetectionTargets({moving, Box("barrier", 1, 1)}, Preset("small"));
  ASSERT_TRUE(t.ok()) << t.status();
  ASSERT_EQ(t->future.sizes(), (std::vector<int64_t>{2, kFutureSteps, 2}));
  EXPECT_TRUE(torch::allclose(t->future[0].narrow(0, 0, 2), torch::tensor({{1.0f, -0.5f}, {2.5f, -1.0f}})));
  EXPECT_EQ(t->future_valid[0].sum().item<int64_t>(), 2);
  EXPECT_TRUE(t->future_valid[0][1].item<bool>());
  EXPECT_FALSE(t->future_valid[0][2].item<bool>());
  EXPECT_EQ(t->future_valid[1].sum().item<int64_t>(), 0);  // no future
}

TEST(DetectionTargetsTest, PlanningTargetIsTheEgoFutureAndTheCommand) {
  Frame frame;
  frame.command = DrivingCommand::kTurnLeft;
  EXPECT_EQ(MakePlanningTarget(frame).valid.sum().item<int64_t>(), 0);  // no ground truth
  frame.ground_truth.emplace();
  EXPECT_EQ(MakePlanningTarget(frame).valid.sum().item<int64_t>(), 0);  // no ego future
  FutureTrajectory& ego = frame.ground_truth->ego_future.emplace();
  for (size_t k = 0; k < static_cast<size_t>(kFutureSteps); ++k) {
    ego.xy[k] = {2.0 * static_cast<double>(k + 1), 0.1 * static_cast<double>(k)};
    ego.valid[k] = true;
  }
  const PlanningTarget target = MakePlanningTarget(frame);
  EXPECT_EQ(target.command, 1);
  EXPECT_EQ(target.valid.sum().item<int64_t>(), kFutureSteps);
  EXPECT_TRUE(torch::allclose(target.future[5], torch::tensor({12.0f, 0.5f})));
}

}  // namespace
}  // namespace mambabev
