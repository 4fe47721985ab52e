#include "tools/synth/synth_scene.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "base/attributes.h"
#include "scene/box_util.h"
#include "scene/scene_io.h"
#include "tools/synth/rigid.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

std::string TempDir(const std::string& name) {
  const fs::path dir = fs::path(::testing::TempDir()) / ("synth_scene_test_" + name);
  fs::remove_all(dir);
  return dir.string();
}

std::string ReadFile(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Every file under `dir`, relative path -> bytes.
std::map<std::string, std::string> ReadTree(const std::string& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) files[fs::relative(e.path(), dir).string()] = ReadFile(e.path());
  }
  return files;
}

SynthOptions SmallOptions(uint64_t seed) {
  SynthOptions o;
  o.seed = seed;
  o.frames = 3;
  o.width = 224;
  o.height = 126;
  o.objects = 30;
  return o;
}

std::string Write(const SynthOptions& o, const std::string& name) {
  const std::string dir = TempDir(name);
  const absl::Status st = WriteSyntheticScene(GenerateWorld(o), o, dir);
  EXPECT_TRUE(st.ok()) << st;
  return dir;
}

// One scene shared by the ground-truth tests (writing it takes a second).
const Scene& SharedScene() {
  static const Scene* scene = [] {
    const SynthOptions o = SmallOptions(7);
    const std::string dir = Write(o, "shared");
    absl::StatusOr<Scene> s = ReadScene(dir);  // validating, with the image check
    EXPECT_TRUE(s.ok()) << s.status();
    return new Scene(s.ok() ? *s : Scene());
  }();
  return *scene;
}

TEST(SynthSceneTest, SameSeedGivesIdenticalFilesAndOtherSeedsDiffer) {
  const std::map<std::string, std::string> a = ReadTree(Write(SmallOptions(7), "a"));
  const std::map<std::string, std::string> b = ReadTree(Write(SmallOptions(7), "b"));
  const std::map<std::string, std::string> c = ReadTree(Write(SmallOptions(8), "c"));
  EXPECT_EQ(a.size(), 1u + 3u * 6u);  // scene.json and 3 frames x 6 cameras
  EXPECT_TRUE(a == b);
  ASSERT_EQ(a.size(), c.size());
  EXPECT_NE(a.at("scene.json"), c.at("scene.json"));
  EXPECT_NE(a.at("images/000000/CAM_FRONT.jpg"), c.at("images/000000/CAM_FRONT.jpg"));
}

TEST(SynthSceneTest, ReadsBackValidWithRigAndTimestamps) {
  const Scene& s = SharedScene();
  ASSERT_EQ(s.frames.size(), 3u);
  EXPECT_EQ(s.name, "synth-7-000");
  EXPECT_EQ(s.cameras, (std::vector<std::string>{"CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT",
                                                 "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"}));
  for (size_t k = 0; k < s.frames.size(); ++k) {
    const Frame& f = s.frames[k];
    EXPECT_EQ(f.timestamp_us, kSynthEpochUs + 500000 * static_cast<int64_t>(k));
    const CameraFrame& front = f.cameras[0];
    EXPECT_EQ(front.width, 224);
    EXPECT_EQ(front.height, 126);
    EXPECT_NEAR(front.intrinsics[0], 1266.0 * 224 / 1600, 1e-9);  // fx scaled
    EXPECT_NEAR(front.intrinsics[5], 450.0 * 126 / 900, 1e-9);    // cy scaled
    EXPECT_EQ(front.image_path, "images/00000" + std::to_string(k) + "/CAM_FRONT.jpg");
    ASSERT_TRUE(f.ground_truth.has_value());
    EXPECT_GT(f.ground_truth->boxes.size(), 10u);
  }
}

TEST(SynthSceneTest, EgoAndGlobalFieldsAgreeWithTheEgoPose) {
  for (const Frame& f : SharedScene().frames) {
    const double ego_yaw = QuaternionYaw(f.ego_pose.rotation);
    for (const GroundTruthBox& b : f.ground_truth->boxes) {
      const Vec3 g = TransformPoint(f.ego_pose, b.center_ego);
      for (int i = 0; i < 3; ++i) EXPECT_NEAR(g[i], b.center_global[i], 1e-9);
      EXPECT_NEAR(WrapAngle(QuaternionYaw(b.rotation_global) - ego_yaw - b.yaw_ego), 0.0, 1e-9);
      const Vec3 v =
          Rotate(Conjugate(f.ego_pose.rotation), {b.velocity_global[0], b.velocity_global[1], 0.0});
      EXPECT_NEAR(v[0], b.velocity_ego[0], 1e-9);
      EXPECT_NEAR(v[1], b.velocity_ego[1], 1e-9);
      EXPECT_NEAR(b.center_ego[2], 0.5 * b.size_wlh[2], 1e-9);  // on the ground
      EXPECT_LE(std::fabs(b.center_ego[0]), kAnnotatedHalfRangeM);
      EXPECT_LE(std::fabs(b.center_ego[1]), kAnnotatedHalfRangeM);
      EXPECT_EQ(b.attribute_name,
                DefaultAttributeName(b.class_name,
                                     std::hypot(b.velocity_global[0], b.velocity_global[1])));
    }
  }
}

std::map<std::string, const GroundTruthBox*> ByInstance(const Frame& f) {
  std::map<std::string, const GroundTruthBox*> m;
  for (const GroundTruthBox& b : f.ground_truth->boxes) m[b.instance_id] = &b;
  return m;
}

TEST(SynthSceneTest, VelocitiesAreDisplacementsOverTime) {
  const Scene& s = SharedScene();
  const auto prev = ByInstance(s.frames[0]), cur = ByInstance(s.frames[1]),
             next = ByInstance(s.frames[2]);
  const double dt = (s.frames[2].timestamp_us - s.frames[0].timestamp_us) * 1e-6;
  int checked = 0, moving = 0;
  for (const auto& [id, b] : cur) {
    if (!prev.count(id) || !next.count(id)) continue;
    EXPECT_EQ(prev.at(id)->size_wlh, b->size_wlh);
    EXPECT_EQ(next.at(id)->class_name, b->class_name);
    for (int i = 0; i < 2; ++i) {
      EXPECT_NEAR(b->velocity_global[i],
                  (next.at(id)->center_global[i] - prev.at(id)->center_global[i]) / dt, 1e-6)
          << b->class_name << " " << id;
    }
    ++checked;
    moving += std::hypot(b->velocity_global[0], b->velocity_global[1]) > 1.0;
  }
  EXPECT_GT(checked, 10);
  EXPECT_GT(moving, 3);
}

TEST(SynthSceneTest, FuturesMatchLaterFramesInTheCurrentEgoFrame) {
  const Scene& s = SharedScene();  // 2 Hz: future step 1 (0.5 s) is the next frame
  for (int k = 0; k + 1 < 3; ++k) {
    const Frame& f = s.frames[k];
    const Frame& g = s.frames[k + 1];
    const Vec3 ego_next = InverseTransformPoint(f.ego_pose, g.ego_pose.translation);
    ASSERT_TRUE(f.ground_truth->ego_future.has_value());
    EXPECT_NEAR(f.ground_truth->ego_future->xy[0][0], ego_next[0], 1e-9);
    EXPECT_NEAR(f.ground_truth->ego_future->xy[0][1], ego_next[1], 1e-9);
    const double lateral_right = -f.ground_truth->ego_future->xy[kFutureSteps - 1][1];
    const DrivingCommand expected = lateral_right >= 2.0    ? DrivingCommand::kTurnRight
                                    : lateral_right <= -2.0 ? DrivingCommand::kTurnLeft
                                                            : DrivingCommand::kGoStraight;
    EXPECT_EQ(f.command, expected);
    // CAN speed against the ego's displacement (the speed varies smoothly; 0.5 s apart).
    EXPECT_NEAR(f.can.velocity_mps[0], std::hypot(ego_next[0], ego_next[1]) / 0.5, 0.4);
    const auto next = ByInstance(g);
    int checked = 0;
    for (const GroundTruthBox& b : f.ground_truth->boxes) {
      if (!next.count(b.instance_id)) continue;
      const Vec3 p = InverseTransformPoint(f.ego_pose, next.at(b.instance_id)->center_global);
      ASSERT_TRUE(b.future.has_value());
      EXPECT_EQ(b.future->NumValid(), kFutureSteps);
      EXPECT_NEAR(b.future->xy[0][0], p[0], 1e-9);
      EXPECT_NEAR(b.future->xy[0][1], p[1], 1e-9);
      ++checked;
    }
    EXPECT_GT(checked, 10);
  }
}

TEST(SynthSceneTest, PointCountsFollowVisibilityAndClass) {
  int with_points = 0, total = 0;
  for (const Frame& f : SharedScene().frames) {
    for (const GroundTruthBox& b : f.ground_truth->boxes) {
      ++total;
      with_points += b.num_lidar_pts > 0;
      EXPECT_GE(b.num_lidar_pts, 0);
      if (b.class_name == "pedestrian" || b.class_name == "traffic_cone" || b.num_lidar_pts == 0) {
        EXPECT_EQ(b.num_radar_pts, 0) << b.class_name;
      }
      const double dist = std::hypot(b.center_ego[0], b.center_ego[1]);
      if (dist > 75.0) {
        EXPECT_EQ(b.num_lidar_pts, 0);
      }
    }
  }
  EXPECT_GT(with_points, total / 3);
}

TEST(SynthSceneTest, RejectsBadOptionsNamingTheField) {
  SynthOptions o = SmallOptions(1);
  o.hz = 0.0;
  absl::Status st = ValidateSynthOptions(o);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(st.message(), "hz: 0 is out of range (expected (0, 20])");
  o = SmallOptions(1);
  o.width = 8;
  EXPECT_EQ(ValidateSynthOptions(o).message(), "width: 8 is out of range (expected 16..4096)");
  EXPECT_EQ(WriteSyntheticScene(GenerateWorld(SmallOptions(1)), o, TempDir("bad")).code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mambabev
