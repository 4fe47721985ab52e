#include "scene/nuscenes_tables.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <functional>

#include "absl/strings/str_cat.h"
#include "scene/nuscenes_fixture.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

class NuScenesTablesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = (fs::path(::testing::TempDir()) / "nuscenes_tables_test").string();
    fs::remove_all(root_);
    tables_ = NuScenesFixtureTables();
  }

  absl::StatusOr<NuScenesTables> WriteAndLoad() {
    const absl::Status written = WriteNuScenesFixture(tables_, root_);
    if (!written.ok()) return written;
    return LoadNuScenesTables(root_, "v1.0-mini");
  }

  std::string File(const std::string& table) const {
    return (fs::path(root_) / "v1.0-mini" / (table + ".json")).string();
  }

  std::string root_;
  std::map<std::string, Json> tables_;
};

TEST_F(NuScenesTablesTest, ReadsTypedRowsIndexedByToken) {
  absl::StatusOr<NuScenesTables> t = WriteAndLoad();
  ASSERT_TRUE(t.ok()) << t.status();
  ASSERT_EQ(t->scene.rows().size(), 2u);
  EXPECT_EQ(t->scene.rows()[0].name, "scene-0001");
  EXPECT_EQ(t->scene.rows()[1].first_sample_token, "b0");
  EXPECT_EQ(t->sample.file(), File("sample"));

  const NuScenesSample* a1 = t->sample.Find("a1");
  ASSERT_NE(a1, nullptr);
  EXPECT_EQ(a1->timestamp_us, kFixtureT0Us + 500000);
  EXPECT_EQ(a1->prev, "a0");
  EXPECT_EQ(a1->next, "a2");
  EXPECT_EQ(a1->scene_token, "scene-a");
  EXPECT_EQ(t->sample.Find("nope"), nullptr);

  const NuScenesCalibratedSensor* front = t->calibrated_sensor.Find("cs-CAM_FRONT");
  ASSERT_NE(front, nullptr);
  ASSERT_TRUE(front->camera_intrinsic.has_value());
  EXPECT_DOUBLE_EQ((*front->camera_intrinsic)[0], 1266.4);
  EXPECT_DOUBLE_EQ((*front->camera_intrinsic)[2], 816.3);
  EXPECT_DOUBLE_EQ((*front->camera_intrinsic)[5], 491.5);
  EXPECT_DOUBLE_EQ((*front->camera_intrinsic)[8], 1.0);
  EXPECT_DOUBLE_EQ(front->sensor_to_ego.translation[0], 1.70);
  EXPECT_FALSE(t->calibrated_sensor.Find("cs-LIDAR_TOP")->camera_intrinsic.has_value());
  EXPECT_EQ(t->sensor.Find("sensor-RADAR_FRONT")->modality, "radar");

  const NuScenesAnnotation* car = t->sample_annotation.Find("ann-car-a2");
  ASSERT_NE(car, nullptr);
  EXPECT_EQ(car->sample_token, "a2");
  EXPECT_EQ(car->instance_token, "inst-car");
  ASSERT_EQ(car->attribute_tokens.size(), 1u);
  EXPECT_EQ(car->attribute_tokens[0], "attr-vehicle.moving");
  EXPECT_DOUBLE_EQ(car->translation[0], 112.5);
  EXPECT_DOUBLE_EQ(car->size_wlh[1], 4.5);
  EXPECT_EQ(car->prev, "ann-car-a1");
  EXPECT_EQ(car->next, "ann-car-a3");
  EXPECT_EQ(car->num_lidar_pts, 12);
  EXPECT_EQ(car->num_radar_pts, 3);
  EXPECT_EQ(t->instance.Find("inst-dog")->category_token, "cat-animal");
  EXPECT_EQ(t->category.Find("cat-animal")->name, "animal");
  EXPECT_EQ(t->attribute.Find("attr-cycle.with_rider")->name, "cycle.with_rider");
}

TEST_F(NuScenesTablesTest, KeepsKeyframesAndTheirPosesOnly) {
  absl::StatusOr<NuScenesTables> t = WriteAndLoad();
  ASSERT_TRUE(t.ok()) << t.status();
  // 7 samples x 8 sensors keyframes; the two sweeps and their poses are dropped.
  EXPECT_EQ(tables_["sample_data"].size(), 7u * 8 + 2);
  EXPECT_EQ(t->sample_data.rows().size(), 7u * 8);
  EXPECT_EQ(t->ego_pose.rows().size(), 7u * 8);
  for (const NuScenesSampleData& d : t->sample_data.rows()) EXPECT_TRUE(d.is_key_frame);
  EXPECT_EQ(t->ego_pose.Find(absl::StrCat("ep-CAM_FRONT-", kFixtureT0Us + 250000)), nullptr);

  ASSERT_EQ(t->sample_data_of_sample.at("a3").size(), 8u);
  const NuScenesSampleData& first = t->sample_data.rows()[t->sample_data_of_sample.at("a3")[0]];
  EXPECT_EQ(first.sample_token, "a3");
  EXPECT_EQ(first.width, 16);
  EXPECT_EQ(first.height, 9);
  // a1: car, dog, rack, bicycle in the rack, in file order.
  const std::vector<size_t>& anns = t->annotations_of_sample.at("a1");
  ASSERT_EQ(anns.size(), 4u);
  EXPECT_EQ(t->sample_annotation.rows()[anns[0]].token, "ann-car-a1");
  EXPECT_EQ(t->sample_annotation.rows()[anns[3]].token, "ann-bike-rack-a1");
}

TEST_F(NuScenesTablesTest, GetNamesTheReferrerAndTheTable) {
  absl::StatusOr<NuScenesTables> t = WriteAndLoad();
  ASSERT_TRUE(t.ok()) << t.status();
  const absl::StatusOr<const NuScenesSample*> missing =
      t->sample.Get("zz", NuScenesReferrer(t->scene, "scene-a", "first_sample_token"));
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().message(),
            File("scene") +
                ": scene \"scene-a\".first_sample_token: \"zz\" is not a token of "
                "sample (" +
                File("sample") + ")");
}

TEST_F(NuScenesTablesTest, MissingVersionOrTable) {
  ASSERT_TRUE(WriteNuScenesFixture(tables_, root_).ok());
  absl::StatusOr<NuScenesTables> t = LoadNuScenesTables(root_, "v1.0-trainval");
  ASSERT_FALSE(t.ok());
  EXPECT_EQ(t.status().code(), absl::StatusCode::kNotFound);
  EXPECT_NE(t.status().message().find("v1.0-trainval: not a directory"), std::string::npos)
      << t.status();

  fs::remove(File("instance"));
  t = LoadNuScenesTables(root_, "v1.0-mini");
  ASSERT_FALSE(t.ok());
  EXPECT_EQ(t.status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(t.status().message(), File("instance") + ": missing nuScenes table \"instance\"");
}

TEST_F(NuScenesTablesTest, MalformedRowsNameFileRowAndField) {
  const std::vector<std::pair<std::function<void()>, std::string>> cases = {
      {[&] { (*FixtureRow(tables_, "sample", "a3"))["timestamp"] = "soon"; },
       File("sample") + ": [3].timestamp: expected an integer"},
      {[&] { FixtureRow(tables_, "sample_annotation", "ann-car-a0")->erase("num_lidar_pts"); },
       File("sample_annotation") + ": [0].num_lidar_pts: missing field"},
      {[&] {
         (*FixtureRow(tables_, "ego_pose",
                      "ep-LIDAR_TOP-" + std::to_string(kFixtureT0Us)))["rotation"] =
             Json::array({1.0, 0.0, 0.0, 0.5});
       },
       "rotation: not a unit quaternion (norm 1.11803"},
      {[&] {
         (*FixtureRow(tables_, "sample_annotation", "ann-ped-a2"))["size"] =
             Json::array({0.6, 0.0, 1.8});
       },
       ".size: sizes must be > 0, got 0"},
      {[&] {
         (*FixtureRow(tables_, "calibrated_sensor", "cs-CAM_BACK"))["camera_intrinsic"] =
             Json::array({Json::array({1.0, 0.0})});
       },
       File("calibrated_sensor") + ": [3].camera_intrinsic: expected [] or 3x3 numbers"},
      {[&] { tables_["category"].push_back(tables_["category"][0]); },
       File("category") + ": [14]: token: duplicate token \"cat-vehicle.car\" (also [0])"},
      {[&] { tables_["scene"] = Json::object(); }, File("scene") + ": expected an array"},
  };
  for (const auto& [mutate, message] : cases) {
    SetUp();
    mutate();
    const absl::StatusOr<NuScenesTables> t = WriteAndLoad();
    ASSERT_FALSE(t.ok()) << message;
    EXPECT_EQ(t.status().code(), absl::StatusCode::kInvalidArgument) << t.status();
    EXPECT_NE(t.status().message().find(message), std::string::npos) << t.status();
  }
}

}  // namespace
}  // namespace mambabev
