#include "scene/scene_io.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "scene/geometry.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

// A fresh empty directory under the test's temporary directory.
std::string TempDir(const std::string& name) {
  const fs::path dir = fs::path(::testing::TempDir()) / ("scene_io_test_" + name);
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir.string();
}

// A box at ego-frame position (x, y), heading yaw_ego, with the global fields derived from the
// frame's ego pose, as a converter would write it.
GroundTruthBox MakeBox(const Pose& ego, const std::string& cls, double x, double y,
                       double yaw_ego) {
  GroundTruthBox b;
  b.class_name = cls;
  b.instance_id = cls + "-1";
  b.center_ego = {x, y, 0.8};
  b.center_global = TransformPoint(ego, b.center_ego);
  b.size_wlh = {1.9, 4.5, 1.6};
  b.yaw_ego = yaw_ego;
  b.rotation_global = Multiply(ego.rotation, YawToQuaternion(yaw_ego));
  b.velocity_ego = {2.0, 0.5};
  const Vec3 vg = Rotate(ego.rotation, {2.0, 0.5, 0.0});
  b.velocity_global = {vg[0], vg[1]};
  b.attribute_name = "vehicle.moving";
  b.num_lidar_pts = 12;
  b.num_radar_pts = 1;
  return b;
}

// Two frames, two cameras, ground truth with a future, an unknown velocity and a rack.
Scene MakeScene() {
  Scene s;
  s.name = "unit-scene";
  s.description = "two frames for the reader tests";
  s.cameras = {"CAM_FRONT", "CAM_BACK"};
  for (int i = 0; i < 2; ++i) {
    Frame f;
    f.sample_token = "tok" + std::to_string(i);
    f.timestamp_us = 1000000 + 500000 * i;
    f.ego_pose.translation = {100.0 + i, 200.0, 0.0};
    f.ego_pose.rotation = YawToQuaternion(0.3);
    for (const std::string& cam_name : s.cameras) {
      CameraFrame cam;
      cam.name = cam_name;
      cam.image_path = "images/" + std::to_string(i) + "/" + cam_name + ".jpg";
      cam.width = 64;
      cam.height = 36;
      cam.intrinsics = {50.0, 0.0, 32.0, 0.0, 50.0, 18.0, 0.0, 0.0, 1.0};
      cam.camera_to_ego.translation = {1.5, 0.0, 1.6};
      cam.camera_to_ego.rotation = {0.5, -0.5, 0.5, -0.5};
      f.cameras.push_back(cam);
    }
    f.can.velocity_mps = {2.0, 0.0, 0.0};
    f.can.yaw_rate_radps = 0.01;
    f.command = DrivingCommand::kTurnLeft;
    GroundTruth gt;
    gt.boxes.push_back(MakeBox(f.ego_pose, "car", 10.0, -2.0, 0.2));
    GroundTruthBox barrier = MakeBox(f.ego_pose, "barrier", 5.0, 3.0, 1.0);
    barrier.velocity_ego = {std::nan(""), std::nan("")};
    barrier.velocity_global = {std::nan(""), std::nan("")};
    barrier.attribute_name = "";
    barrier.num_radar_pts = -1;
    gt.boxes.push_back(barrier);
    FutureTrajectory fut;
    for (int t = 0; t < kFutureSteps; ++t) {
      fut.xy[t] = {10.0 + t, -2.0};
      fut.valid[t] = t < 4;
    }
    fut.yaw_ego = std::array<double, kFutureSteps>{0.2, 0.2, 0.2, 0.2, 0.2, 0.2};
    gt.boxes[0].future = fut;
    FutureTrajectory ego_fut;
    for (int t = 0; t < kFutureSteps; ++t) {
      ego_fut.xy[t] = {1.0 * (t + 1), 0.0};
      ego_fut.valid[t] = true;
    }
    gt.ego_future = ego_fut;
    gt.bicycle_racks.push_back(RackBox{{110.0, 200.0, 0.5}, {2.0, 6.0, 1.0}, {1.0, 0.0, 0.0, 0.0}});
    f.ground_truth = gt;
    s.frames.push_back(f);
  }
  return s;
}

void WriteImages(const Scene& s, const std::string& dir) {
  for (const Frame& f : s.frames) {
    for (const CameraFrame& c : f.cameras) {
      const fs::path p = fs::path(dir) / c.image_path;
      fs::create_directories(p.parent_path());
      std::ofstream(p) << "jpeg bytes";
    }
  }
}

// Writes `doc` as dir/scene.json and returns the reader's status message.
std::string ReadError(const Json& doc, const std::string& dir) {
  std::ofstream(fs::path(dir) / "scene.json") << doc.dump();
  const absl::StatusOr<Scene> s = ReadScene(dir);
  EXPECT_FALSE(s.ok());
  return s.ok() ? "" : std::string(s.status().message());
}

TEST(SceneIoTest, WriteThenReadRoundTrips) {
  const std::string dir = TempDir("roundtrip");
  const Scene s = MakeScene();
  WriteImages(s, dir);
  ASSERT_TRUE(WriteScene(s, dir).ok());
  const absl::StatusOr<Scene> r = ReadScene(dir);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->name, "unit-scene");
  ASSERT_EQ(r->frames.size(), 2u);
  const Frame& f = r->frames[1];
  EXPECT_EQ(f.sample_token, "tok1");
  EXPECT_EQ(f.timestamp_us, 1500000);
  EXPECT_EQ(f.command, DrivingCommand::kTurnLeft);
  EXPECT_EQ(f.cameras[1].image_path, "images/1/CAM_BACK.jpg");
  EXPECT_DOUBLE_EQ(f.cameras[0].intrinsics[2], 32.0);
  EXPECT_DOUBLE_EQ(f.can.yaw_rate_radps, 0.01);
  ASSERT_TRUE(f.ground_truth.has_value());
  const GroundTruthBox& car = f.ground_truth->boxes[0];
  EXPECT_EQ(car.center_global, s.frames[1].ground_truth->boxes[0].center_global);
  EXPECT_EQ(car.NumPoints(), 13);
  ASSERT_TRUE(car.future.has_value());
  EXPECT_EQ(car.future->NumValid(), 4);
  EXPECT_DOUBLE_EQ(car.future->xy[3][0], 13.0);
  EXPECT_TRUE(car.future->yaw_ego.has_value());
  const GroundTruthBox& barrier = f.ground_truth->boxes[1];
  EXPECT_TRUE(std::isnan(barrier.velocity_global[0]));
  EXPECT_EQ(barrier.NumPoints(), 12);
  EXPECT_EQ(f.ground_truth->ego_future->NumValid(), 6);
  EXPECT_EQ(f.ground_truth->bicycle_racks.size(), 1u);
}

class SceneErrorTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = TempDir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    scene_ = MakeScene();
    WriteImages(scene_, dir_);
    doc_ = SceneToJson(scene_);
  }
  std::string Prefix() const { return (fs::path(dir_) / "scene.json").string() + ": "; }

  std::string dir_;
  Scene scene_;
  Json doc_;
};

TEST_F(SceneErrorTest, IntrinsicsMustBe3x3) {
  doc_["frames"][0]["cameras"][1]["intrinsics"][2] = Json::array({0.0, 1.0});
  EXPECT_EQ(ReadError(doc_, dir_),
            Prefix() + "frames[0].cameras[1].intrinsics: expected 3x3 numbers");
}

TEST_F(SceneErrorTest, NonUnitQuaternion) {
  doc_["frames"][1]["ground_truth"]["boxes"][0]["rotation_global"] = Json::array({2.0, 0, 0, 0});
  EXPECT_EQ(ReadError(doc_, dir_),
            Prefix() +
                "frames[1].ground_truth.boxes[0].rotation_global: not a unit quaternion "
                "(norm 2)");
}

TEST_F(SceneErrorTest, TimestampsMustIncrease) {
  doc_["frames"][1]["timestamp_us"] = 1000000;
  EXPECT_EQ(ReadError(doc_, dir_),
            Prefix() + "frames[1].timestamp_us: 1000000 is not after frames[0] (1000000)");
}

TEST_F(SceneErrorTest, MissingImageIsNotFound) {
  fs::remove(fs::path(dir_) / "images/1/CAM_BACK.jpg");
  std::ofstream(fs::path(dir_) / "scene.json") << doc_.dump();
  const absl::StatusOr<Scene> s = ReadScene(dir_);
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(s.status().message().find("frames[1].cameras[1].image: file not found"),
            std::string::npos)
      << s.status();
  EXPECT_TRUE(ReadScene(dir_, {/*check_images=*/false}).ok());
}

TEST_F(SceneErrorTest, UnknownClassName) {
  doc_["frames"][0]["ground_truth"]["boxes"][1]["class_name"] = "tram";
  EXPECT_EQ(ReadError(doc_, dir_),
            Prefix() +
                "frames[0].ground_truth.boxes[1].class_name: unknown class \"tram\" "
                "(expected a nuScenes detection class)");
}

TEST_F(SceneErrorTest, EgoCentreMustAgreeWithGlobal) {
  doc_["frames"][0]["ground_truth"]["boxes"][0]["center_ego"][1] = -2.5;
  EXPECT_EQ(ReadError(doc_, dir_)
                .find(Prefix() + "frames[0].ground_truth.boxes[0].center_ego: "
                                 "disagrees with center_global"),
            0u);
}

TEST_F(SceneErrorTest, MissingFieldIsNamed) {
  doc_["frames"][1].erase("can");
  EXPECT_EQ(ReadError(doc_, dir_), Prefix() + "frames[1].can: missing field");
}

TEST_F(SceneErrorTest, FutureMaskMustBeAPrefix) {
  doc_["frames"][0]["ground_truth"]["boxes"][0]["future"]["valid"][5] = true;
  EXPECT_EQ(ReadError(doc_, dir_), Prefix() +
                                       "frames[0].ground_truth.boxes[0].future.valid: must "
                                       "be a prefix mask (valid steps first)");
}

TEST_F(SceneErrorTest, OtherConventionsAreRejected) {
  doc_["conventions"]["ego_frame"] = "x_right_y_forward_z_up";
  EXPECT_EQ(ReadError(doc_, dir_), Prefix() +
                                       "conventions.ego_frame: expected "
                                       "\"x_forward_y_left_z_up\", got "
                                       "\"x_right_y_forward_z_up\"");
}

TEST_F(SceneErrorTest, CameraOrderMustMatchTheSceneList) {
  std::swap(doc_["frames"][0]["cameras"][0], doc_["frames"][0]["cameras"][1]);
  EXPECT_EQ(ReadError(doc_, dir_)
                .find(Prefix() + "frames[0].cameras[0].name: expected "
                                 "\"CAM_FRONT\""),
            0u);
}

TEST(SceneIoTest, WriterRejectsInvalidScenes) {
  Scene s = MakeScene();
  s.frames[1].sample_token = "tok0";
  const std::string dir = TempDir("writer");
  const absl::Status st = WriteScene(s, dir);
  EXPECT_EQ(st.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("frames[1].sample_token: duplicate token \"tok0\""),
            std::string::npos);
  EXPECT_FALSE(fs::exists(fs::path(dir) / "scene.json"));
}

TEST(SceneIoTest, FindSceneDirsExpandsParents) {
  const std::string root = TempDir("find");
  for (const char* name : {"b_scene", "a_scene"}) {
    fs::create_directories(fs::path(root) / name);
    std::ofstream(fs::path(root) / name / "scene.json") << "{}";
  }
  fs::create_directories(fs::path(root) / "not_a_scene");
  const auto dirs = FindSceneDirs({root, (fs::path(root) / "b_scene").string()});
  ASSERT_TRUE(dirs.ok()) << dirs.status();
  ASSERT_EQ(dirs->size(), 3u);
  EXPECT_EQ(fs::path((*dirs)[0]).filename(), "a_scene");
  EXPECT_EQ(fs::path((*dirs)[1]).filename(), "b_scene");
  EXPECT_EQ(FindSceneDirs({(fs::path(root) / "not_a_scene").string()}).status().code(),
            absl::StatusCode::kNotFound);
}

TEST(SceneIoTest, DocumentationExampleIsValid) {
  std::ifstream in(std::string(MAMBABEV_SOURCE_DIR) + "/docs/scene_format.md");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::string doc = ss.str();
  const size_t begin = doc.find("```json\n");
  ASSERT_NE(begin, std::string::npos);
  const size_t end = doc.find("```", begin + 8);
  const std::string dir = TempDir("doc_example");
  std::ofstream(fs::path(dir) / "scene.json") << doc.substr(begin + 8, end - begin - 8);
  const absl::StatusOr<Scene> s = ReadScene(dir, {/*check_images=*/false});
  ASSERT_TRUE(s.ok()) << s.status();
  ASSERT_EQ(s->frames.size(), 1u);
  EXPECT_EQ(s->frames[0].ground_truth->boxes.size(), 2u);
  EXPECT_EQ(s->frames[0].ground_truth->boxes[0].future->NumValid(), 4);
}

}  // namespace
}  // namespace mambabev
