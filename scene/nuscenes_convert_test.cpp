// Conversion of the fixture release (nuscenes_fixture.h) checked against hand-computed values.
// Scene-0001's ego faces global +y, so a global offset (dx, dy) is (dy, -dx) in its ego frame.
#include "scene/nuscenes_convert.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>

#include "absl/strings/str_cat.h"
#include "scene/nuscenes_fixture.h"
#include "scene/scene_io.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

constexpr double kEps = 1e-9;

class NuScenesConvertTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = (fs::path(::testing::TempDir()) / "nuscenes_convert_test").string();
    fs::remove_all(root_);
    tables_ = NuScenesFixtureTables();
  }

  absl::StatusOr<std::vector<ConvertedScene>> Convert(const std::vector<std::string>& names = {}) {
    const absl::Status written = WriteNuScenesFixture(tables_, root_);
    if (!written.ok()) return written;
    absl::StatusOr<NuScenesTables> t = LoadNuScenesTables(root_, "v1.0-mini");
    if (!t.ok()) return t.status();
    return ConvertNuScenes(*t, root_, names);
  }

  std::string File(const std::string& table) const {
    return (fs::path(root_) / "v1.0-mini" / (table + ".json")).string();
  }

  // Converts everything; scenes_[0] is scene-0001, scenes_[1] scene-0002.
  void ConvertAll() {
    absl::StatusOr<std::vector<ConvertedScene>> s = Convert();
    ASSERT_TRUE(s.ok()) << s.status();
    ASSERT_EQ(s->size(), 2u);
    scenes_ = std::move(*s);
  }

  const Frame& FrameA(int k) const { return scenes_[0].scene.frames[k]; }

  std::string root_;
  std::map<std::string, Json> tables_;
  std::vector<ConvertedScene> scenes_;
};

void ExpectVec3(const Vec3& got, const Vec3& want) {
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(got[a], want[a], kEps) << "axis " << a;
}

void ExpectVec2(const Vec2& got, const Vec2& want) {
  for (int a = 0; a < 2; ++a) EXPECT_NEAR(got[a], want[a], kEps) << "axis " << a;
}

TEST(NuScenesDetectionClassTest, DevkitMapping) {
  EXPECT_EQ(NuScenesDetectionClass("vehicle.car"), "car");
  EXPECT_EQ(NuScenesDetectionClass("human.pedestrian.adult"), "pedestrian");
  EXPECT_EQ(NuScenesDetectionClass("human.pedestrian.child"), "pedestrian");
  EXPECT_EQ(NuScenesDetectionClass("human.pedestrian.construction_worker"), "pedestrian");
  EXPECT_EQ(NuScenesDetectionClass("human.pedestrian.police_officer"), "pedestrian");
  EXPECT_EQ(NuScenesDetectionClass("vehicle.bus.bendy"), "bus");
  EXPECT_EQ(NuScenesDetectionClass("vehicle.bus.rigid"), "bus");
  EXPECT_EQ(NuScenesDetectionClass("vehicle.construction"), "construction_vehicle");
  EXPECT_EQ(NuScenesDetectionClass("vehicle.trailer"), "trailer");
  EXPECT_EQ(NuScenesDetectionClass("vehicle.truck"), "truck");
  EXPECT_EQ(NuScenesDetectionClass("vehicle.bicycle"), "bicycle");
  EXPECT_EQ(NuScenesDetectionClass("vehicle.motorcycle"), "motorcycle");
  EXPECT_EQ(NuScenesDetectionClass("movable_object.barrier"), "barrier");
  EXPECT_EQ(NuScenesDetectionClass("movable_object.trafficcone"), "traffic_cone");
  for (const char* dropped :
       {"animal", "human.pedestrian.wheelchair", "human.pedestrian.stroller",
        "human.pedestrian.personal_mobility", "movable_object.debris",
        "movable_object.pushable_pullable", "static_object.bicycle_rack",
        "vehicle.emergency.ambulance", "vehicle.emergency.police", "vehicle.ego", "car"}) {
    EXPECT_EQ(NuScenesDetectionClass(dropped), "") << dropped;
  }
}

TEST_F(NuScenesConvertTest, SceneFramesAndEgoPoses) {
  ConvertAll();
  const Scene& a = scenes_[0].scene;
  EXPECT_EQ(a.name, "scene-0001");
  EXPECT_EQ(a.description, "fixture scene-0001");
  EXPECT_EQ(a.cameras, (std::vector<std::string>{"CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT",
                                                 "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"}));
  ASSERT_EQ(a.frames.size(), 5u);
  EXPECT_EQ(scenes_[1].scene.frames.size(), 2u);
  const Frame& f = FrameA(2);
  EXPECT_EQ(f.sample_token, "a2");
  EXPECT_EQ(f.timestamp_us, kFixtureT0Us + 1000000);
  // The LIDAR_TOP keyframe's ego pose at t = 1 s: (100, 204, 0), yaw 90 degrees.
  ExpectVec3(f.ego_pose.translation, {100.0, 204.0, 0.0});
  EXPECT_NEAR(f.ego_pose.rotation[0], std::sqrt(0.5), kEps);
  EXPECT_NEAR(f.ego_pose.rotation[3], std::sqrt(0.5), kEps);
}

TEST_F(NuScenesConvertTest, CameraCalibrationInTheFramesEgoFrame) {
  ConvertAll();
  const CameraFrame& front = FrameA(2).cameras[0];
  EXPECT_EQ(front.name, "CAM_FRONT");
  EXPECT_EQ(front.image_path, "images/000002/CAM_FRONT.jpg");
  EXPECT_EQ(front.width, 16);
  EXPECT_EQ(front.height, 9);
  const std::array<double, 9> k = {1266.4, 0.0, 816.3, 0.0, 1266.4, 491.5, 0.0, 0.0, 1.0};
  EXPECT_EQ(front.intrinsics, k);
  // The camera was read 0.02 s before the keyframe, 0.08 m further back along the ego's x:
  // calibrated (1.70, 0, 1.50) becomes (1.62, 0, 1.50) in the LIDAR_TOP-time ego frame.
  ExpectVec3(front.camera_to_ego.translation, {1.62, 0.0, 1.50});
  const Quat optical = {0.5, -0.5, 0.5, -0.5};
  for (int i = 0; i < 4; ++i) EXPECT_NEAR(front.camera_to_ego.rotation[i], optical[i], kEps);
  const CameraFrame& back_left = FrameA(2).cameras[4];
  EXPECT_EQ(back_left.name, "CAM_BACK_LEFT");
  ExpectVec3(back_left.camera_to_ego.translation, {0.96, 0.48, 1.56});
  // scene-0002's ego (facing +x) moves (2, 4.4) m/s: 0.02 s earlier is (-0.04, -0.088).
  ExpectVec3(scenes_[1].scene.frames[1].cameras[0].camera_to_ego.translation, {1.66, -0.088, 1.50});
  // The image to place is the release's keyframe JPEG.
  const SceneImage& image = scenes_[0].images[2 * 6];
  EXPECT_EQ(image.image_path, "images/000002/CAM_FRONT.jpg");
  EXPECT_EQ(image.source,
            (fs::path(root_) / absl::StrCat("samples/CAM_FRONT/scene-0001__CAM_FRONT__",
                                            kFixtureT0Us + 1000000 - 20000, ".jpg"))
                .string());
}

TEST_F(NuScenesConvertTest, BoxesInGlobalAndEgoFrames) {
  ConvertAll();
  ASSERT_TRUE(FrameA(2).ground_truth.has_value());
  const std::vector<GroundTruthBox>& boxes = FrameA(2).ground_truth->boxes;
  ASSERT_EQ(boxes.size(), 3u);  // car, pedestrian, bus in table order
  const GroundTruthBox& car = boxes[0];
  EXPECT_EQ(car.class_name, "car");
  EXPECT_EQ(car.instance_id, "inst-car");
  ExpectVec3(car.center_global, {112.5, 211.0, 1.0});
  // Offset (12.5, 7, 1) from the ego, which faces +y.
  ExpectVec3(car.center_ego, {7.0, -12.5, 1.0});
  ExpectVec3(car.size_wlh, {2.0, 4.5, 1.6});
  EXPECT_NEAR(car.rotation_global[0], 1.0, kEps);
  EXPECT_NEAR(car.yaw_ego, -M_PI / 2, kEps);
  EXPECT_EQ(car.attribute_name, "vehicle.moving");
  EXPECT_EQ(car.num_lidar_pts, 12);
  EXPECT_EQ(car.num_radar_pts, 3);
  EXPECT_FALSE(car.future.has_value());
  EXPECT_EQ(boxes[1].class_name, "pedestrian");
  EXPECT_EQ(boxes[1].attribute_name, "pedestrian.standing");
  EXPECT_EQ(boxes[1].num_lidar_pts, 5);
  EXPECT_EQ(boxes[1].num_radar_pts, 0);
  EXPECT_EQ(boxes[2].class_name, "bus");
}

TEST_F(NuScenesConvertTest, VelocitiesAsTheDevkitDerivesThem) {
  ConvertAll();
  const GroundTruthBox& car2 = FrameA(2).ground_truth->boxes[0];
  // Centred: a1 (111, 210.5) to a3 (113, 211.5) over 1 s.
  ExpectVec2(car2.velocity_global, {2.0, 1.0});
  ExpectVec2(car2.velocity_ego, {1.0, -2.0});
  // One-sided at the ends: a0 -> a1 and a3 -> a4 over 0.5 s.
  ExpectVec2(FrameA(0).ground_truth->boxes[0].velocity_global, {2.0, 1.0});
  ExpectVec2(FrameA(4).ground_truth->boxes[0].velocity_global, {4.0, 1.0});
  // Seen once: unknown.
  const GroundTruthBox& ped = FrameA(2).ground_truth->boxes[1];
  EXPECT_TRUE(std::isnan(ped.velocity_global[0]) && std::isnan(ped.velocity_global[1]));
  EXPECT_TRUE(std::isnan(ped.velocity_ego[0]) && std::isnan(ped.velocity_ego[1]));
  // The truck's only neighbour is 2 s away (> 1.5 s): unknown at both ends.
  const GroundTruthBox& truck0 = FrameA(0).ground_truth->boxes[1];
  ASSERT_EQ(truck0.class_name, "truck");
  EXPECT_TRUE(std::isnan(truck0.velocity_global[0]));
  EXPECT_EQ(truck0.attribute_name, "vehicle.parked");
  ASSERT_EQ(FrameA(4).ground_truth->boxes[1].class_name, "truck");
  EXPECT_TRUE(std::isnan(FrameA(4).ground_truth->boxes[1].velocity_global[0]));
  // The bus's centred difference spans 2 s, within the doubled limit of 3 s: (134 - 130) / 2.
  const GroundTruthBox& bus2 = FrameA(2).ground_truth->boxes[2];
  ExpectVec2(bus2.velocity_global, {2.0, 0.0});
  ExpectVec2(FrameA(0).ground_truth->boxes[2].velocity_global, {1.0, 0.0});
  ExpectVec2(FrameA(4).ground_truth->boxes[2].velocity_global, {3.0, 0.0});
}

TEST_F(NuScenesConvertTest, ClassMappingAndBicycleRacks) {
  ConvertAll();
  // a1: the car and the bicycle; the animal is dropped, the rack is a rack.
  const GroundTruth& a1 = *FrameA(1).ground_truth;
  ASSERT_EQ(a1.boxes.size(), 2u);
  EXPECT_EQ(a1.boxes[0].class_name, "car");
  EXPECT_EQ(a1.boxes[1].class_name, "bicycle");
  EXPECT_EQ(a1.boxes[1].attribute_name, "cycle.without_rider");
  ASSERT_EQ(a1.bicycle_racks.size(), 1u);
  ExpectVec3(a1.bicycle_racks[0].center_global, {105.0, 203.0, 0.5});
  ExpectVec3(a1.bicycle_racks[0].size_wlh, {1.0, 3.0, 1.2});
  EXPECT_NEAR(a1.bicycle_racks[0].rotation_global[0], 1.0, kEps);
  EXPECT_TRUE(PointInBox(a1.bicycle_racks[0].center_global, a1.bicycle_racks[0].size_wlh,
                         a1.bicycle_racks[0].rotation_global, a1.boxes[1].center_global));
  EXPECT_TRUE(FrameA(0).ground_truth->bicycle_racks.empty());

  // scene-0002: one box per remaining class, the wheelchair dropped, the child a pedestrian.
  const std::vector<GroundTruthBox>& b0 = scenes_[1].scene.frames[0].ground_truth->boxes;
  std::vector<std::string> classes;
  for (const GroundTruthBox& b : b0) classes.push_back(b.class_name);
  EXPECT_EQ(classes,
            (std::vector<std::string>{"construction_vehicle", "trailer", "motorcycle", "bicycle",
                                      "traffic_cone", "barrier", "pedestrian"}));
  EXPECT_EQ(b0[4].attribute_name, "");
  EXPECT_EQ(b0[6].attribute_name, "pedestrian.moving");
  ExpectVec2(b0[6].velocity_global, {2.0, 0.0});
}

TEST_F(NuScenesConvertTest, CanSignalsEgoFutureAndCommandFromPoses) {
  ConvertAll();
  // scene-0001: 4 m/s straight ahead, in the ego frame, at every frame.
  for (int k = 0; k < 5; ++k) {
    ExpectVec3(FrameA(k).can.velocity_mps, {4.0, 0.0, 0.0});
    ExpectVec3(FrameA(k).can.acceleration_mps2, {0.0, 0.0, 0.0});
    EXPECT_NEAR(FrameA(k).can.yaw_rate_radps, 0.0, kEps);
    EXPECT_EQ(FrameA(k).command, DrivingCommand::kGoStraight);
  }
  const FutureTrajectory& future = *FrameA(0).ground_truth->ego_future;
  EXPECT_EQ(future.NumValid(), 4);
  for (int j = 0; j < 4; ++j) ExpectVec2(future.xy[j], {2.0 * (j + 1), 0.0});
  EXPECT_EQ(FrameA(4).ground_truth->ego_future->NumValid(), 0);
  // scene-0002 drifts 2.2 m left by b1: VAD's rule on the LIDAR_TOP x (right) says turn left.
  const Frame& b0 = scenes_[1].scene.frames[0];
  ExpectVec3(b0.can.velocity_mps, {2.0, 4.4, 0.0});
  ExpectVec2(b0.ground_truth->ego_future->xy[0], {1.0, 2.2});
  EXPECT_EQ(b0.command, DrivingCommand::kTurnLeft);
  EXPECT_EQ(scenes_[1].scene.frames[1].command, DrivingCommand::kGoStraight);
}

TEST_F(NuScenesConvertTest, SelectsScenesByName) {
  absl::StatusOr<std::vector<ConvertedScene>> s = Convert({"scene-0002"});
  ASSERT_TRUE(s.ok()) << s.status();
  ASSERT_EQ(s->size(), 1u);
  EXPECT_EQ((*s)[0].scene.name, "scene-0002");
  s = Convert({"scene-0002", "scene-0001"});
  ASSERT_TRUE(s.ok()) << s.status();
  ASSERT_EQ(s->size(), 2u);
  EXPECT_EQ((*s)[1].scene.name, "scene-0001");

  s = Convert({"scene-0009"});
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.status().message(), File("scene") +
                                      ": no scene named \"scene-0009\" (the table "
                                      "has 2: scene-0001, scene-0002)");
  s = Convert({"scene-0001", "scene-0001"});
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().message(), "scene \"scene-0001\" is requested twice");
}

TEST_F(NuScenesConvertTest, UnlabelledReleaseHasNoGroundTruth) {
  tables_["sample_annotation"] = Json::array();
  absl::StatusOr<std::vector<ConvertedScene>> s = Convert();
  ASSERT_TRUE(s.ok()) << s.status();
  for (const Frame& f : (*s)[0].scene.frames) EXPECT_FALSE(f.ground_truth.has_value());
}

TEST_F(NuScenesConvertTest, InputErrorsNameTableTokenAndField) {
  const std::string t0 = std::to_string(kFixtureT0Us);
  const std::string front_a0 = "sd-CAM_FRONT-" + std::to_string(kFixtureT0Us - 20000);
  const std::vector<std::pair<std::function<void()>, std::string>> cases = {
      {[&] { (*FixtureRow(tables_, "sample_data", front_a0))["ego_pose_token"] = "ep-nope"; },
       File("sample_data") + ": sample_data \"" + front_a0 +
           "\".ego_pose_token: \"ep-nope\" is not a token of ego_pose (" + File("ego_pose") + ")"},
      {[&] { (*FixtureRow(tables_, "instance", "inst-bus"))["category_token"] = "cat-x"; },
       File("instance") +
           ": instance \"inst-bus\".category_token: \"cat-x\" is not a token of "
           "category (" +
           File("category") + ")"},
      {[&] { (*FixtureRow(tables_, "sample_annotation", "ann-car-a2"))["next"] = "ann-x"; },
       File("sample_annotation") + ": sample_annotation \"ann-car-a2\".next: \"ann-x\" is not a "
                                   "token of sample_annotation"},
      {[&] { (*FixtureRow(tables_, "sample_annotation", "ann-ped-a2"))["instance_token"] = "i"; },
       File("sample_annotation") + ": sample_annotation \"ann-ped-a2\".instance_token: \"i\" is "
                                   "not a token of instance"},
      {[&] { (*FixtureRow(tables_, "sample", "a1"))["next"] = "a9"; },
       File("sample") + ": sample \"a1\".next: \"a9\" is not a token of sample"},
      {[&] { (*FixtureRow(tables_, "scene", "scene-b"))["first_sample_token"] = "a3"; },
       File("sample") + ": sample \"a3\".scene_token: \"scene-a\", but the sample is in the "
                        "chain of scene \"scene-b\" (scene-0002)"},
      {[&] { (*FixtureRow(tables_, "calibrated_sensor", "cs-RADAR_FRONT"))["sensor_token"] = "s"; },
       File("calibrated_sensor") + ": calibrated_sensor \"cs-RADAR_FRONT\".sensor_token: \"s\" "
                                   "is not a token of sensor"},
      {[&] {
         (*FixtureRow(tables_, "sample_annotation", "ann-car-a1"))["attribute_tokens"] =
             Json::array({"attr-vehicle.moving", "attr-vehicle.parked"});
       },
       File("sample_annotation") + ": sample_annotation \"ann-car-a1\".attribute_tokens: 2 "
                                   "attributes; the devkit's ground truth allows at most one"},
      {[&] {
         Json& rows = tables_["sample_data"];
         rows.erase(rows.begin());  // a0's CAM_FRONT keyframe
       },
       File("sample_data") + ": no keyframe of CAM_FRONT for sample \"a0\""},
  };
  for (const auto& [mutate, message] : cases) {
    SetUp();
    mutate();
    const absl::StatusOr<std::vector<ConvertedScene>> s = Convert();
    ASSERT_FALSE(s.ok()) << message;
    EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument) << s.status();
    EXPECT_NE(s.status().message().find(message), std::string::npos) << s.status();
  }
}

TEST_F(NuScenesConvertTest, MissingImageIsNotFound) {
  ASSERT_TRUE(WriteNuScenesFixture(tables_, root_).ok());
  const std::string back =
      (fs::path(root_) / absl::StrCat("samples/CAM_BACK/scene-0002__CAM_BACK__",
                                      kFixtureT0Us + 100500000 - 20000, ".jpg"))
          .string();
  ASSERT_TRUE(fs::remove(back));
  absl::StatusOr<NuScenesTables> t = LoadNuScenesTables(root_, "v1.0-mini");
  ASSERT_TRUE(t.ok()) << t.status();
  const absl::StatusOr<std::vector<ConvertedScene>> s = ConvertNuScenes(*t, root_, {});
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(s.status().message(),
            absl::StrCat(back, ": image of sample_data \"sd-CAM_BACK-", kFixtureT0Us + 100480000,
                         "\" (CAM_BACK) not found"));
  // Only the scene with the image converts.
  EXPECT_TRUE(ConvertNuScenes(*t, root_, {"scene-0001"}).ok());
}

TEST_F(NuScenesConvertTest, WritesSceneDirectoriesTheReaderAccepts) {
  ConvertAll();
  const std::string out = (fs::path(root_) / "out").string();
  for (const ConvertedScene& s : scenes_) ASSERT_TRUE(WriteConvertedScene(s, out).ok());
  absl::StatusOr<std::vector<std::string>> dirs = FindSceneDirs({out});
  ASSERT_TRUE(dirs.ok()) << dirs.status();
  ASSERT_EQ(dirs->size(), 2u);
  absl::StatusOr<Scene> read = ReadScene((fs::path(out) / "scene-0001").string());
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->frames.size(), 5u);
  EXPECT_EQ(read->frames[2].ground_truth->boxes[0].instance_id, "inst-car");
  EXPECT_TRUE(std::isnan(read->frames[2].ground_truth->boxes[1].velocity_global[0]));
  EXPECT_EQ(read->frames[1].ground_truth->bicycle_racks.size(), 1u);
  // Images are the release's files (hard links on one file system).
  const fs::path image = fs::path(out) / "scene-0001" / "images/000002/CAM_FRONT.jpg";
  EXPECT_TRUE(fs::equivalent(image, scenes_[0].images[12].source));

  // Rewriting replaces the scene; no partial directory is left.
  ASSERT_TRUE(WriteConvertedScene(scenes_[0], out).ok());
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(out)) names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  EXPECT_EQ(names, (std::vector<std::string>{"scene-0001", "scene-0002"}));
}

TEST_F(NuScenesConvertTest, WriteFailuresLeaveNoScene) {
  ConvertAll();
  const fs::path out = fs::path(root_) / "out";
  // A directory of that name that is not a scene is not replaced.
  fs::create_directories(out / "scene-0001" / "mine");
  absl::Status st = WriteConvertedScene(scenes_[0], out.string());
  EXPECT_EQ(st.code(), absl::StatusCode::kFailedPrecondition) << st;
  EXPECT_NE(st.message().find("exists and is not a scene directory"), std::string::npos) << st;
  EXPECT_TRUE(fs::exists(out / "scene-0001" / "mine"));
  // An image that vanished after conversion: nothing named scene-0002 appears.
  ConvertedScene broken = scenes_[1];
  broken.images[3].source = (fs::path(root_) / "gone.jpg").string();
  st = WriteConvertedScene(broken, out.string());
  EXPECT_FALSE(st.ok());
  EXPECT_FALSE(fs::exists(out / "scene-0002"));
  EXPECT_FALSE(fs::exists(out / ".scene-0002.partial"));
}

}  // namespace
}  // namespace mambabev
