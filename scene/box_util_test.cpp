#include "scene/box_util.h"
#include "base/attributes.h"

#include <gtest/gtest.h>

#include <cmath>

#include "scene/scene_io.h"

namespace mambabev {
namespace {

TEST(BoxFromEgoTest, DerivesGlobalFields) {
  Pose ego;
  ego.translation = {100.0, 50.0, 1.0};
  ego.rotation = YawToQuaternion(M_PI / 2);  // ego x axis points along global +y
  const GroundTruthBox b = BoxFromEgo(ego, {10.0, 2.0, 0.5}, {2, 4, 1.5}, 0.25, {3.0, 0.0});
  // Ego (10, 2) rotated by 90 degrees is (-2, 10), plus the translation.
  EXPECT_NEAR(b.center_global[0], 98.0, 1e-12);
  EXPECT_NEAR(b.center_global[1], 60.0, 1e-12);
  EXPECT_NEAR(b.center_global[2], 1.5, 1e-12);
  EXPECT_NEAR(QuaternionYaw(b.rotation_global), M_PI / 2 + 0.25, 1e-12);
  EXPECT_NEAR(b.velocity_global[0], 0.0, 1e-12);
  EXPECT_NEAR(b.velocity_global[1], 3.0, 1e-12);
  const GroundTruthBox unknown =
      BoxFromEgo(ego, {1, 1, 0}, {1, 1, 1}, 0.0, {std::nan(""), std::nan("")});
  EXPECT_TRUE(std::isnan(unknown.velocity_global[0]));
}

TEST(BoxFromEgoTest, PassesSceneValidation) {
  Scene s;
  s.name = "util";
  s.cameras = {"CAM_FRONT"};
  Frame f;
  f.sample_token = "t";
  f.ego_pose.translation = {5, 6, 0};
  f.ego_pose.rotation = Normalized({0.9, 0.05, -0.02, 0.4});  // some pitch and roll too
  CameraFrame cam;
  cam.name = "CAM_FRONT";
  cam.image_path = "a.jpg";
  cam.width = cam.height = 8;
  cam.intrinsics = {4, 0, 4, 0, 4, 4, 0, 0, 1};
  f.cameras = {cam};
  GroundTruth gt;
  GroundTruthBox b = BoxFromEgo(f.ego_pose, {12, -3, 0.7}, {2, 4, 1.5}, -2.5, {1.5, -0.5});
  b.class_name = "truck";
  b.attribute_name = DefaultAttributeName("truck", std::hypot(1.5, -0.5));
  gt.boxes = {b};
  f.ground_truth = gt;
  s.frames = {f};
  EXPECT_TRUE(ValidateScene(s, "/nonexistent", {/*check_images=*/false}).ok());
}

}  // namespace
}  // namespace mambabev
