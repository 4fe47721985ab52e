#include "server/core/detection_postprocess.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <array>
#include <cmath>
#include <string>

namespace mambabev::server {
namespace {

Detections ThreeDetections() {
  Detections d;
  d.boxes = torch::tensor({1.0f, 2.0f, 0.5f, 2.0f, 4.0f, 1.5f, 0.0f, 0.1f, 0.1f,    // car, 0.14 m/s
                           3.0f, 0.0f, 0.0f, 0.6f, 0.8f, 1.7f, 0.0f, 1.0f, 0.0f,    // pedestrian moving
                           5.0f, 5.0f, 0.0f, 0.4f, 0.4f, 1.0f, 0.0f, 0.0f, 0.0f})   // traffic cone
                .reshape({3, 9});
  d.scores = torch::tensor({0.8f, 0.5f, 0.3f});
  d.labels = torch::tensor({int64_t{0}, int64_t{8}, int64_t{9}});
  d.query_index = torch::tensor({int64_t{4}, int64_t{7}, int64_t{9}});
  return d;
}

TEST(DetectionPostprocessTest, NamesAttributesThresholdAndCount) {
  FrameOptions o;
  std::vector<Detection> all = ToFrameDetections(ThreeDetections(), o, Pose{});
  ASSERT_EQ(all.size(), 3u);
  EXPECT_EQ(all[0].class_name, "car");
  EXPECT_EQ(all[0].attribute, "vehicle.parked");  // 0.14 m/s <= 0.2
  EXPECT_EQ(all[1].class_name, "pedestrian");
  EXPECT_EQ(all[1].attribute, "pedestrian.moving");
  EXPECT_EQ(all[2].class_name, "traffic_cone");
  EXPECT_EQ(all[2].attribute, "");
  EXPECT_DOUBLE_EQ(all[1].ego.size[2], 1.7f);
  EXPECT_FALSE(all[0].global.has_value());

  o.score_threshold = 0.5f;  // inclusive
  EXPECT_EQ(ToFrameDetections(ThreeDetections(), o, Pose{}).size(), 2u);
  o.score_threshold = 0.0f;
  o.max_detections = 1;
  const auto one = ToFrameDetections(ThreeDetections(), o, Pose{});
  ASSERT_EQ(one.size(), 1u);
  EXPECT_FLOAT_EQ(one[0].score, 0.8f);
}

TEST(DetectionPostprocessTest, GlobalBoxRotatesByThePoseAndTranslates) {
  Pose pose;
  pose.translation = {10.0, 20.0, 1.0};
  pose.rotation = {std::cos(M_PI / 4), 0.0, 0.0, std::sin(M_PI / 4)};  // yaw +90 degrees
  Box3d ego;
  ego.center = {1.0, 0.0, 0.5};
  ego.size = {2.0, 4.0, 1.5};
  ego.yaw = 0.3;
  ego.velocity = {2.0, 1.0};
  const Box3d g = BoxToGlobal(ego, pose);
  EXPECT_NEAR(g.center[0], 10.0, 1e-12);
  EXPECT_NEAR(g.center[1], 21.0, 1e-12);
  EXPECT_NEAR(g.center[2], 1.5, 1e-12);
  EXPECT_NEAR(g.yaw, 0.3 + M_PI / 2, 1e-12);
  EXPECT_NEAR(g.velocity[0], -1.0, 1e-12);
  EXPECT_NEAR(g.velocity[1], 2.0, 1e-12);
  EXPECT_EQ(g.size, ego.size);

  FrameOptions o;
  o.want_global = true;
  const auto d = ToFrameDetections(ThreeDetections(), o, pose);
  ASSERT_TRUE(d[0].global.has_value());
  EXPECT_NEAR(d[0].global->center[0], 10.0 - 2.0, 1e-6);
  EXPECT_NEAR(d[0].global->center[1], 20.0 + 1.0, 1e-6);
}

TEST(DetectionPostprocessTest, ForecastsAreTimedAndRotatedIntoTheGlobalFrame) {
  Detections d = ThreeDetections();
  // [3 detections, 2 modes, 2 steps, 2]: detection i, mode m, step t at (i + t + 1, m).
  d.forecasts = torch::zeros({3, 2, 2, 2});
  for (int i = 0; i < 3; ++i)
    for (int m = 0; m < 2; ++m)
      for (int t = 0; t < 2; ++t) {
        d.forecasts[i][m][t][0] = static_cast<float>(i + t + 1);
        d.forecasts[i][m][t][1] = static_cast<float>(m);
      }
  d.forecast_scores = torch::tensor({0.75f, 0.25f}).repeat({3, 1});
  Pose pose;
  pose.translation = {10.0, 20.0, 1.0};
  pose.rotation = {std::cos(M_PI / 4), 0.0, 0.0, std::sin(M_PI / 4)};  // yaw +90 degrees
  FrameOptions o;
  EXPECT_TRUE(ToFrameDetections(d, o, pose, {1'000'000, 500'000})[0].forecasts.empty());  // not asked
  o.want_forecasts = true;
  o.want_global = true;
  const std::vector<Detection> out = ToFrameDetections(d, o, pose, {1'000'000, 500'000});
  ASSERT_EQ(out[1].forecasts.size(), 2u);
  const Forecast& f = out[1].forecasts[1];
  EXPECT_FLOAT_EQ(f.probability, 0.25f);
  ASSERT_EQ(f.points.size(), 2u);
  EXPECT_EQ(f.points[0].timestamp_us, 1'500'000);
  EXPECT_EQ(f.points[1].timestamp_us, 2'000'000);
  EXPECT_DOUBLE_EQ(f.points[1].ego[0], 3.0);  // i = 1, t = 1
  EXPECT_DOUBLE_EQ(f.points[1].ego[1], 1.0);  // m = 1
  ASSERT_TRUE(f.points[1].global.has_value());
  EXPECT_NEAR((*f.points[1].global)[0], 10.0 - 1.0, 1e-9);  // R(90) (3, 1) + t
  EXPECT_NEAR((*f.points[1].global)[1], 20.0 + 3.0, 1e-9);
}

TEST(DetectionPostprocessTest, ThePlanOfTheFrameCommandAndAllPlansOnRequest) {
  torch::Tensor plan = torch::zeros({kDrivingCommands, 3, 2});
  for (int k = 0; k < kDrivingCommands; ++k)
    for (int t = 0; t < 3; ++t) plan[k][t][0] = static_cast<float>(10 * k + t);
  FrameRequest request;
  request.timestamp_us = 5'000'000;
  request.command = DrivingCommand::kTurnLeft;
  FrameResult result;
  AttachPlans(plan, request, {5'000'000, 500'000}, result);
  EXPECT_FALSE(result.plan.has_value());  // not asked
  request.options.want_plan = true;
  AttachPlans(plan, request, {5'000'000, 500'000}, result);
  ASSERT_TRUE(result.plan.has_value());
  EXPECT_EQ(result.plan->command, DrivingCommand::kTurnLeft);
  ASSERT_EQ(result.plan->points.size(), 3u);
  EXPECT_DOUBLE_EQ(result.plan->points[2].ego[0], 12.0);  // command 1, step 2
  EXPECT_EQ(result.plan->points[2].timestamp_us, 6'500'000);
  EXPECT_FALSE(result.plan->points[0].global.has_value());
  EXPECT_TRUE(result.all_plans.empty());

  request.options.want_all_plans = true;
  request.command = DrivingCommand::kGoStraight;
  FrameResult all;
  AttachPlans(plan, request, {5'000'000, 500'000}, all);
  ASSERT_EQ(all.all_plans.size(), 3u);
  EXPECT_EQ(all.all_plans[0].command, DrivingCommand::kTurnRight);
  EXPECT_DOUBLE_EQ(all.all_plans[0].points[1].ego[0], 1.0);
  EXPECT_DOUBLE_EQ(all.plan->points[1].ego[0], 21.0);
  EXPECT_THROW(AttachPlans(torch::Tensor(), request, {}, all), std::invalid_argument);
}

}  // namespace
}  // namespace mambabev::server
