// The grid's frame and BEVFormer's CAN-bus layout (model/grid_frame.h) on hand-checked values.
#include "model/grid_frame.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "model/core/ego_motion.h"

namespace mambabev {
namespace {

Pose YawPose(double x, double y, double z, double yaw) {
  Pose p;
  p.translation = {x, y, z};
  p.rotation = {std::cos(yaw / 2), 0.0, 0.0, std::sin(yaw / 2)};
  return p;
}

torch::Tensor Row(const std::array<float, 18>& can) {
  return torch::tensor(std::vector<float>(can.begin(), can.end())).unsqueeze(0);
}

torch::Tensor MotionTensor(const Mat4& m) {
  torch::Tensor t = torch::empty({1, 4, 4});
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) t[0][i][j] = static_cast<float>(m[i][j]);
  return t;
}

// A left turn of 13.75 degrees across yaw 0 (-0.05 rad to 0.19 rad) while moving.
TEST(GridFrameTest, BevFormerCanBusAcrossYawZero) {
  const Pose prev = YawPose(412.25, 1180.5, 0.61, -0.05), cur = YawPose(414.0, 1181.75, 0.65, 0.19);
  CanSignals signals;
  signals.velocity_mps = {4.0, 0.5, 0.0};
  const torch::Tensor can = Row(CanBusVector(cur, &prev, signals));
  const torch::Tensor out =
      BevFormerCanBus(can, MotionTensor(CurrentToPrevious(prev, cur)), torch::tensor({true}))[0];
  EXPECT_NEAR(out[0].item<double>(), 1.75, 1e-5);  // global x, y, z since the previous frame
  EXPECT_NEAR(out[1].item<double>(), 1.25, 1e-5);
  EXPECT_NEAR(out[2].item<double>(), 0.04, 1e-5);
  EXPECT_NEAR(out[16].item<double>(), 0.19, 1e-6);  // patch angle, radians in [0, 2 pi)
  // 10.886 - 357.135 degrees: BEVFormer subtracts the patch angles without wrapping.
  EXPECT_NEAR(out[17].item<double>(), 0.19 * 180 / M_PI - (360 - 0.05 * 180 / M_PI), 1e-4);
  EXPECT_NEAR(out[17].item<double>(), -346.25, 0.01);
  for (int i = 3; i < 16; ++i) EXPECT_EQ(out[i].item<float>(), can[0][i].item<float>()) << i;
}

TEST(GridFrameTest, BevFormerCanBusWithoutHistoryZeroesTheMotion) {
  const Pose cur = YawPose(414.0, 1181.75, 0.65, -0.05);
  const torch::Tensor out =
      BevFormerCanBus(Row(CanBusVector(cur, nullptr, CanSignals{})), torch::eye(4).unsqueeze(0),
                      torch::tensor({false}))[0];
  for (int i : {0, 1, 2, 17}) EXPECT_EQ(out[i].item<float>(), 0.0f) << i;
  EXPECT_NEAR(out[16].item<double>(), 2 * M_PI - 0.05, 1e-6);  // -0.05 rad as a patch angle
}

// The nominal LIDAR_TOP: LiDAR x is the ego's -y, LiDAR y the ego's x.
TEST(GridFrameTest, LidarBoxesTurnIntoTheEgoFrame) {
  const ModelConfig config = Preset("bevformer-tiny");
  Detections lidar;
  // Heading along LiDAR x (mmdet3d v0.17 yaw -pi/2), moving along LiDAR y.
  lidar.boxes = torch::tensor({{1.0f, 2.0f, 0.5f, 1.8f, 4.5f, 1.6f, static_cast<float>(-M_PI / 2),
                                0.0f, 3.0f}});
  lidar.scores = torch::tensor({0.9f});
  lidar.labels = torch::tensor({int64_t{0}});
  lidar.query_index = torch::tensor({int64_t{7}});
  const Detections ego = DetectionsToEgo(lidar, config);
  const std::vector<float> expected = {2.0f + 0.943713f, -1.0f, 0.5f + 1.84023f, 1.8f, 4.5f, 1.6f,
                                       static_cast<float>(-M_PI / 2), 3.0f, 0.0f};
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(ego.boxes[0][i].item<float>(), expected[i], 1e-5) << i;
  EXPECT_TRUE(torch::equal(ego.query_index, lidar.query_index));
}

TEST(GridFrameTest, LidarGridProjectsThroughEgoToImageTimesLidarToEgo) {
  const ModelConfig config = Preset("bevformer-tiny");
  BatchInput input = ZeroBatchInput(config, 1, torch::kCPU);
  input.ego2img = torch::randn({1, config.num_cameras, 4, 4});
  const BatchInput grid = InGridFrame(input, config);
  // A point 10 m ahead of the LiDAR (its y) is 10.94 m ahead of the ego origin.
  const torch::Tensor p_lidar = torch::tensor({0.0f, 10.0f, 0.0f, 1.0f});
  const torch::Tensor p_ego = torch::tensor({10.943713f, 0.0f, 1.84023f, 1.0f});
  EXPECT_TRUE(torch::allclose(grid.ego2img.matmul(p_lidar), input.ego2img.matmul(p_ego), 1e-5, 1e-5));
  // No history: the motion stays the identity in the LiDAR frame.
  EXPECT_TRUE(torch::allclose(grid.cur_to_prev, input.cur_to_prev, 0, 1e-6));
}

TEST(GridFrameTest, EgoGridAndMambaBevLayoutPassTheInputThrough) {
  const ModelConfig config = Preset("tiny");
  BatchInput input = ZeroBatchInput(config, 1, torch::kCPU);
  input.can_bus = torch::randn({1, 18});
  const BatchInput grid = InGridFrame(input, config);
  EXPECT_TRUE(torch::equal(grid.ego2img, input.ego2img));
  EXPECT_TRUE(torch::equal(grid.can_bus, input.can_bus));
  EXPECT_TRUE(torch::equal(grid.cur_to_prev, input.cur_to_prev));
}

}  // namespace
}  // namespace mambabev
