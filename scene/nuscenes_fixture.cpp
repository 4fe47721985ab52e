#include "scene/nuscenes_fixture.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <vector>

#include "absl/strings/str_cat.h"
#include "scene/geometry.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

constexpr int kImageWidth = 16;
constexpr int kImageHeight = 9;
constexpr int64_t kCameraLeadUs = 20000;  // cameras are read 0.02 s before the sample

Json YawQuat(double yaw_deg) {
  const Quat q = YawToQuaternion(yaw_deg * M_PI / 180.0);
  return Json(q);
}

struct Placement {  // one annotation of a track
  int sample;       // index into the scene's samples
  Vec3 translation;
  double yaw_deg = 0.0;
};

class FixtureBuilder {
 public:
  FixtureBuilder() {
    for (const char* name :
         {"scene", "sample", "sample_data", "calibrated_sensor", "sensor", "ego_pose",
          "sample_annotation", "instance", "category", "attribute"}) {
      tables_[name] = Json::array();
    }
    for (const char* a :
         {"vehicle.moving", "vehicle.parked", "vehicle.stopped", "pedestrian.moving",
          "pedestrian.standing", "pedestrian.sitting_lying_down", "cycle.with_rider",
          "cycle.without_rider"}) {
      tables_["attribute"].push_back(
          Json{{"token", absl::StrCat("attr-", a)}, {"name", a}, {"description", ""}});
    }
    AddSensors();
  }

  std::map<std::string, Json> Take() { return std::move(tables_); }

  // Samples <prefix>0.. at t0 + k * 0.5 s; ego_at(t) is the ego pose t seconds after t0.
  void AddScene(const std::string& name, const std::string& prefix, int samples, int64_t t0_us,
                const std::function<Json(double)>& ego_at) {
    const std::string scene_token = "scene-" + prefix;
    tables_["scene"].push_back(Json{{"token", scene_token},
                                    {"log_token", "log-" + prefix},
                                    {"nbr_samples", samples},
                                    {"first_sample_token", prefix + "0"},
                                    {"last_sample_token", absl::StrCat(prefix, samples - 1)},
                                    {"name", name},
                                    {"description", "fixture " + name}});
    for (int k = 0; k < samples; ++k) {
      const std::string token = absl::StrCat(prefix, k);
      const int64_t t_us = t0_us + k * 500000;
      tables_["sample"].push_back(
          Json{{"token", token},
               {"timestamp", t_us},
               {"prev", k == 0 ? "" : absl::StrCat(prefix, k - 1)},
               {"next", k + 1 == samples ? "" : absl::StrCat(prefix, k + 1)},
               {"scene_token", scene_token}});
      for (const std::string& channel : channels_) {
        const bool camera = channel.rfind("CAM_", 0) == 0;
        const int64_t read_us = camera ? t_us - kCameraLeadUs : t_us;
        AddSampleData(token, channel, read_us, true,
                      absl::StrCat("samples/", channel, "/", name, "__", channel, "__", read_us,
                                   camera ? ".jpg" : ".pcd.bin"),
                      camera, ego_at(1e-6 * (read_us - t0_us)));
      }
      if (k == 0) {  // a sweep between the keyframes
        const int64_t read_us = t_us + 250000;
        AddSampleData(token, "CAM_FRONT", read_us, false,
                      absl::StrCat("sweeps/CAM_FRONT/", name, "__CAM_FRONT__", read_us, ".jpg"),
                      true, ego_at(1e-6 * (read_us - t0_us)));
      }
    }
  }

  void AddCategory(const std::string& name) {
    tables_["category"].push_back(
        Json{{"token", "cat-" + name}, {"name", name}, {"description", ""}});
  }

  // A track of instance `instance` ("inst-<id>"): annotations linked prev/next in order.
  void AddTrack(const std::string& id, const std::string& category, const std::string& attribute,
                const std::string& scene_prefix, const Vec3& size_wlh, int lidar, int radar,
                const std::vector<Placement>& placements) {
    const std::string instance = "inst-" + id;
    auto ann = [&](size_t i) {
      return absl::StrCat("ann-", id, "-", scene_prefix, placements[i].sample);
    };
    tables_["instance"].push_back(Json{{"token", instance},
                                       {"category_token", "cat-" + category},
                                       {"nbr_annotations", placements.size()},
                                       {"first_annotation_token", ann(0)},
                                       {"last_annotation_token", ann(placements.size() - 1)}});
    for (size_t i = 0; i < placements.size(); ++i) {
      Json attributes = Json::array();
      if (!attribute.empty()) attributes.push_back("attr-" + attribute);
      tables_["sample_annotation"].push_back(
          Json{{"token", ann(i)},
               {"sample_token", absl::StrCat(scene_prefix, placements[i].sample)},
               {"instance_token", instance},
               {"visibility_token", "4"},
               {"attribute_tokens", attributes},
               {"translation", placements[i].translation},
               {"size", size_wlh},
               {"rotation", YawQuat(placements[i].yaw_deg)},
               {"prev", i == 0 ? "" : ann(i - 1)},
               {"next", i + 1 == placements.size() ? "" : ann(i + 1)},
               {"num_lidar_pts", lidar},
               {"num_radar_pts", radar}});
    }
  }

 private:
  void AddSensor(const std::string& channel, const std::string& modality, const Json& translation,
                 const Json& rotation, const Json& intrinsic) {
    tables_["sensor"].push_back(
        Json{{"token", "sensor-" + channel}, {"channel", channel}, {"modality", modality}});
    tables_["calibrated_sensor"].push_back(Json{{"token", "cs-" + channel},
                                                {"sensor_token", "sensor-" + channel},
                                                {"translation", translation},
                                                {"rotation", rotation},
                                                {"camera_intrinsic", intrinsic}});
    channels_.push_back(channel);
  }

  void AddSensors() {
    const Json k = Json::array({Json::array({1266.4, 0.0, 816.3}),
                                Json::array({0.0, 1266.4, 491.5}), Json::array({0.0, 0.0, 1.0})});
    // Optical frame (x right, y down, z forward) of a camera facing ego yaw `deg`.
    auto camera_rotation = [](double deg) {
      const Quat facing = YawToQuaternion(deg * M_PI / 180.0);
      return Json(Normalized(Multiply(facing, Quat{0.5, -0.5, 0.5, -0.5})));
    };
    AddSensor("CAM_FRONT", "camera", Json::array({1.70, 0.00, 1.50}), camera_rotation(0), k);
    AddSensor("CAM_FRONT_RIGHT", "camera", Json::array({1.55, -0.49, 1.50}), camera_rotation(-55),
              k);
    AddSensor("CAM_FRONT_LEFT", "camera", Json::array({1.52, 0.49, 1.51}), camera_rotation(55), k);
    AddSensor("CAM_BACK", "camera", Json::array({0.03, 0.00, 1.57}), camera_rotation(180), k);
    AddSensor("CAM_BACK_LEFT", "camera", Json::array({1.04, 0.48, 1.56}), camera_rotation(110), k);
    AddSensor("CAM_BACK_RIGHT", "camera", Json::array({1.03, -0.48, 1.59}), camera_rotation(-110),
              k);
    AddSensor("LIDAR_TOP", "lidar", Json::array({0.94, 0.0, 1.84}), YawQuat(-90), Json::array());
    AddSensor("RADAR_FRONT", "radar", Json::array({3.41, 0.0, 0.5}), YawQuat(0), Json::array());
  }

  void AddSampleData(const std::string& sample, const std::string& channel, int64_t t_us,
                     bool key_frame, const std::string& filename, bool camera,
                     const Json& ego_pose) {
    const std::string token = absl::StrCat("sd-", channel, "-", t_us);
    const std::string ego_token = absl::StrCat("ep-", channel, "-", t_us);
    Json pose = ego_pose;
    pose["token"] = ego_token;
    pose["timestamp"] = t_us;
    tables_["ego_pose"].push_back(pose);
    tables_["sample_data"].push_back(Json{{"token", token},
                                          {"sample_token", sample},
                                          {"ego_pose_token", ego_token},
                                          {"calibrated_sensor_token", "cs-" + channel},
                                          {"timestamp", t_us},
                                          {"fileformat", camera ? "jpg" : "pcd"},
                                          {"is_key_frame", key_frame},
                                          {"height", camera ? kImageHeight : 0},
                                          {"width", camera ? kImageWidth : 0},
                                          {"filename", filename},
                                          {"prev", ""},
                                          {"next", ""}});
  }

  std::map<std::string, Json> tables_;
  std::vector<std::string> channels_;
};

Json EgoPose(double x, double y, double yaw_deg) {
  return Json{{"translation", Json::array({x, y, 0.0})}, {"rotation", YawQuat(yaw_deg)}};
}

}  // namespace

std::map<std::string, Json> NuScenesFixtureTables() {
  FixtureBuilder b;
  b.AddScene("scene-0001", "a", 5, kFixtureT0Us,
             [](double t) { return EgoPose(100.0, 200.0 + 4.0 * t, 90.0); });
  b.AddScene("scene-0002", "b", 2, kFixtureT0Us + 100000000,
             [](double t) { return EgoPose(500.0 + 2.0 * t, 600.0 + 4.4 * t, 0.0); });
  for (const char* c : {"vehicle.car", "human.pedestrian.adult", "human.pedestrian.child",
                        "human.pedestrian.wheelchair", "animal", "vehicle.truck",
                        "vehicle.bus.rigid", "static_object.bicycle_rack", "vehicle.bicycle",
                        "vehicle.motorcycle", "vehicle.construction", "vehicle.trailer",
                        "movable_object.trafficcone", "movable_object.barrier"}) {
    b.AddCategory(c);
  }
  std::vector<Placement> car;
  const double car_x[] = {110.0, 111.0, 112.5, 113.0, 115.0};
  for (int k = 0; k < 5; ++k) car.push_back({k, {car_x[k], 210.0 + 0.5 * k, 1.0}});
  b.AddTrack("car", "vehicle.car", "vehicle.moving", "a", {2.0, 4.5, 1.6}, 12, 3, car);
  b.AddTrack("ped", "human.pedestrian.adult", "pedestrian.standing", "a", {0.6, 0.7, 1.8}, 5, 0,
             {{2, {101.0, 205.0, 0.9}}});
  b.AddTrack("dog", "animal", "", "a", {0.4, 0.8, 0.5}, 3, 0, {{1, {102.0, 204.0, 0.3}}});
  b.AddTrack("gap", "vehicle.truck", "vehicle.parked", "a", {2.5, 7.0, 3.0}, 40, 2,
             {{0, {120.0, 200.0, 1.5}}, {4, {121.0, 204.0, 1.5}}});
  b.AddTrack("bus", "vehicle.bus.rigid", "vehicle.moving", "a", {2.9, 11.0, 3.5}, 60, 4,
             {{0, {130.0, 220.0, 1.7}}, {2, {131.0, 220.0, 1.7}}, {4, {134.0, 220.0, 1.7}}});
  b.AddTrack("rack", "static_object.bicycle_rack", "", "a", {1.0, 3.0, 1.2}, 8, 0,
             {{1, {105.0, 203.0, 0.5}}});
  b.AddTrack("bike-rack", "vehicle.bicycle", "cycle.without_rider", "a", {0.6, 1.7, 1.1}, 6, 0,
             {{1, {105.0, 203.2, 0.5}}});
  struct Other {
    const char* id;
    const char* category;
    const char* attribute;
    Vec3 at;
    Vec3 size;
  };
  const Other others[] = {
      {"cv", "vehicle.construction", "vehicle.parked", {512.0, 604.0, 1.5}, {2.8, 6.0, 3.0}},
      {"trailer", "vehicle.trailer", "vehicle.parked", {520.0, 596.0, 1.8}, {2.5, 10.0, 3.5}},
      {"moto", "vehicle.motorcycle", "cycle.with_rider", {508.0, 603.0, 0.8}, {0.8, 2.1, 1.4}},
      {"bike", "vehicle.bicycle", "cycle.with_rider", {506.0, 597.0, 0.8}, {0.6, 1.7, 1.2}},
      {"cone", "movable_object.trafficcone", "", {504.0, 602.0, 0.4}, {0.4, 0.4, 0.8}},
      {"barrier", "movable_object.barrier", "", {503.0, 598.0, 0.5}, {2.5, 0.6, 1.0}},
      {"child",
       "human.pedestrian.child",
       "pedestrian.moving",
       {507.0, 600.5, 0.6},
       {0.4, 0.4, 1.2}},
      {"chair", "human.pedestrian.wheelchair", "", {509.0, 599.0, 0.6}, {0.8, 1.0, 1.3}},
  };
  for (const Other& o : others) {
    const Vec3 next = {o.at[0] + 1.0, o.at[1], o.at[2]};
    b.AddTrack(o.id, o.category, o.attribute, "b", o.size, 10, 1, {{0, o.at}, {1, next}});
  }
  return b.Take();
}

absl::Status WriteNuScenesFixture(const std::map<std::string, Json>& tables,
                                  const std::string& dataroot, const std::string& version) {
  const fs::path dir = fs::path(dataroot) / version;
  fs::create_directories(dir);
  for (const auto& [name, rows] : tables) {
    std::ofstream out(dir / (name + ".json"));
    out << rows.dump(1);
    if (!out) return absl::InternalError(absl::StrCat(name, ".json: write failed"));
  }
  const auto it = tables.find("sample_data");
  if (it == tables.end()) return absl::OkStatus();
  const cv::Mat image(kImageHeight, kImageWidth, CV_8UC3, cv::Scalar(150, 120, 90));
  for (const Json& d : it->second) {
    const std::string filename = d["filename"].get<std::string>();
    if (!d["is_key_frame"].get<bool>() || filename.rfind("samples/CAM_", 0) != 0) continue;
    const fs::path path = fs::path(dataroot) / filename;
    fs::create_directories(path.parent_path());
    if (!cv::imwrite(path.string(), image)) {
      return absl::InternalError(absl::StrCat(path.string(), ": cannot write image"));
    }
  }
  return absl::OkStatus();
}

Json* FixtureRow(std::map<std::string, Json>& tables, const std::string& table,
                 const std::string& token) {
  for (Json& row : tables[table]) {
    if (row["token"] == token) return &row;
  }
  return nullptr;
}

}  // namespace mambabev
