#include "tools/eval/velocity_floor.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "scene/geometry.h"

namespace mambabev {
namespace {

constexpr int kCar = 0, kPedestrian = 5;

DetectionBox Box(int cls, double x, double yaw, double vx, double vy, int num_pts = 5) {
  DetectionBox b;
  b.class_index = cls;
  b.translation = {x, 5.0, 0.5};
  b.size_wlh = {2.0, 4.0, 1.5};
  b.rotation = YawToQuaternion(yaw);
  b.velocity = {vx, vy};
  b.num_pts = num_pts;
  return b;
}

TEST(VelocityFloorTest, MeanSpeedIsOverEachClasssMovingBoxesOnly) {
  std::vector<DetectionSample> train(2);
  train[0].gt = {Box(kCar, 0, 0, 6.0, 0.0), Box(kCar, 10, 0, 0.0, 0.0),  // parked: left out
                 Box(kPedestrian, 20, 0, 0.6, 0.8)};
  train[1].gt = {Box(kCar, 0, 0, 0.0, -10.0),
                 Box(kCar, 10, 0, std::numeric_limits<double>::quiet_NaN(), 0.0)};  // unknown
  const ClassSpeeds speeds = MeanMovingSpeeds(train);
  EXPECT_DOUBLE_EQ(speeds.mean_mps[kCar], 8.0);
  EXPECT_EQ(speeds.moving_boxes[kCar], 2);
  EXPECT_DOUBLE_EQ(speeds.mean_mps[kPedestrian], 1.0);
  EXPECT_EQ(speeds.moving_boxes[1], 0);
  EXPECT_EQ(speeds.mean_mps[1], 0.0);
}

TEST(VelocityFloorTest, GuessIsTheClassSpeedAlongTheHeadingOrZeroWhenStill) {
  ClassSpeeds speeds;
  speeds.mean_mps[kCar] = 8.0;
  const Vec2 moving = AppearanceVelocity(speeds, Box(kCar, 10, M_PI / 2, 0.0, 7.0));
  EXPECT_NEAR(moving[0], 0.0, 1e-12);
  EXPECT_NEAR(moving[1], 8.0, 1e-12);
  EXPECT_EQ(AppearanceVelocity(speeds, Box(kCar, 10, 0.3, 0.1, 0.1)), (Vec2{0.0, 0.0}));
}

TEST(VelocityFloorTest, FloorIsTheMeanErrorOverTheBoxesTheDevkitEvaluates) {
  std::vector<DetectionSample> train(1);
  train[0].gt = {Box(kCar, 0, 0, 6.0, 0.0), Box(kCar, 10, 0, 10.0, 0.0)};
  std::vector<DetectionSample> heldout(1);
  heldout[0].token = "s0";
  heldout[0].gt = {Box(kCar, 10, 0, 7.0, 0.0),     // guessed 8: 1 m/s off
                   Box(kCar, 20, 0, 0.0, 0.0),     // parked, guessed 0: 0
                   Box(kCar, 30, 0, 5.0, 0.0, 0),  // no points: not evaluated
                   Box(kCar, 60, 0, 2.0, 0.0),     // beyond the car's 50 m: not evaluated
                   Box(kCar, 40, 0, std::numeric_limits<double>::quiet_NaN(), 0.0)};
  const auto floor = VelocityFloor(MeanMovingSpeeds(train), heldout, DetectionConfig{});
  EXPECT_EQ(floor[kCar].boxes, 2);
  EXPECT_DOUBLE_EQ(floor[kCar].ave_mps, 0.5);
  EXPECT_EQ(floor[kPedestrian].boxes, 0);
  EXPECT_TRUE(std::isnan(floor[kPedestrian].ave_mps));
}

}  // namespace
}  // namespace mambabev
