// The nuScenes tables the converter reads (docs/nuscenes.md), as typed rows indexed by token.
//
// A release stores its tables as JSON arrays in <dataroot>/<version>/<table>.json. Only the
// fields the converter needs are read; each is type-checked, and errors name the file and the row,
// e.g. "nus/v1.0-mini/sample.json: [12].timestamp: expected an integer". Poses map a child frame
// into its parent (sensor -> ego, ego -> global), quaternions are [w, x, y, z] and must be unit
// (within kUnitQuaternionTolerance), translations metres, timestamps microseconds, sizes
// [w, l, h] metres. Tokens follow the devkit: "" in prev / next means none.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "scene/geometry.h"

namespace mambabev {

struct NuScenesScene {
  std::string token;
  std::string name;  // e.g. "scene-0061"
  std::string description;
  std::string first_sample_token;
};

struct NuScenesSample {  // a keyframe
  std::string token;
  int64_t timestamp_us = 0;
  std::string prev, next;
  std::string scene_token;
};

struct NuScenesSampleData {  // one sensor reading; the tables keep keyframes only
  std::string token;
  std::string sample_token;
  std::string ego_pose_token;
  std::string calibrated_sensor_token;
  int64_t timestamp_us = 0;
  bool is_key_frame = false;
  std::string filename;  // relative to the dataroot, e.g. "samples/CAM_FRONT/....jpg"
  int width = 0;         // pixels; 0 for lidar and radar
  int height = 0;
};

struct NuScenesCalibratedSensor {
  std::string token;
  std::string sensor_token;
  Pose sensor_to_ego;
  std::optional<std::array<double, 9>> camera_intrinsic;  // row-major K; cameras only
};

struct NuScenesSensor {
  std::string token;
  std::string channel;   // "CAM_FRONT", "LIDAR_TOP", "RADAR_FRONT", ...
  std::string modality;  // "camera", "lidar", "radar"
};

struct NuScenesEgoPose {
  std::string token;
  int64_t timestamp_us = 0;
  Pose ego_to_global;
};

struct NuScenesAnnotation {
  std::string token;
  std::string sample_token;
  std::string instance_token;
  std::vector<std::string> attribute_tokens;
  Vec3 translation{};                 // box centre, global frame
  Vec3 size_wlh{};                    // all > 0
  Quat rotation{1.0, 0.0, 0.0, 0.0};  // global frame
  std::string prev, next;             // the same instance's neighbouring annotations
  int num_lidar_pts = 0;
  int num_radar_pts = 0;
};

struct NuScenesInstance {
  std::string token;
  std::string category_token;
};

struct NuScenesNamedRow {  // category and attribute
  std::string token;
  std::string name;
};

// One table: its rows in file order and a token index. `name` is the table's name
// ("sample_data"), `file` its path; both appear in errors.
template <typename Row>
class NuScenesTable {
 public:
  NuScenesTable() = default;
  // Precondition: tokens are unique.
  NuScenesTable(std::string name, std::string file, std::vector<Row> rows)
      : name_(std::move(name)), file_(std::move(file)), rows_(std::move(rows)) {
    for (size_t i = 0; i < rows_.size(); ++i) index_.emplace(rows_[i].token, i);
  }

  const std::string& name() const { return name_; }
  const std::string& file() const { return file_; }
  const std::vector<Row>& rows() const { return rows_; }

  // nullptr when no row has `token`.
  const Row* Find(const std::string& token) const {
    const auto it = index_.find(token);
    return it == index_.end() ? nullptr : &rows_[it->second];
  }

  // The row `token` that `referrer` (a description of the referring field, NuScenesReferrer)
  // points to; InvalidArgument "<referrer>: "<token>" is not a token of <name> (<file>)" when
  // the token dangles.
  absl::StatusOr<const Row*> Get(const std::string& token, absl::string_view referrer) const {
    const Row* row = Find(token);
    if (row == nullptr) {
      return absl::InvalidArgumentError(
          absl::StrCat(referrer, ": \"", token, "\" is not a token of ", name_, " (", file_, ")"));
    }
    return row;
  }

 private:
  std::string name_;
  std::string file_;
  std::vector<Row> rows_;
  std::unordered_map<std::string, size_t> index_;
};

// "<file of table>: <table> "<row_token>".<field>", the referrer of NuScenesTable::Get.
template <typename Row>
std::string NuScenesReferrer(const NuScenesTable<Row>& table, const std::string& row_token,
                             absl::string_view field) {
  return absl::StrCat(table.file(), ": ", table.name(), " \"", row_token, "\".", field);
}

struct NuScenesTables {
  NuScenesTable<NuScenesScene> scene;
  NuScenesTable<NuScenesSample> sample;
  NuScenesTable<NuScenesSampleData> sample_data;  // keyframes only (is_key_frame true)
  NuScenesTable<NuScenesCalibratedSensor> calibrated_sensor;
  NuScenesTable<NuScenesSensor> sensor;
  NuScenesTable<NuScenesEgoPose> ego_pose;  // only the poses of keyframe sample_data
  NuScenesTable<NuScenesAnnotation> sample_annotation;
  NuScenesTable<NuScenesInstance> instance;
  NuScenesTable<NuScenesNamedRow> category;
  NuScenesTable<NuScenesNamedRow> attribute;

  // Row indices into sample_data / sample_annotation per sample token, in file order (the
  // devkit's sample["data"] and sample["anns"]). Tokens are not checked here.
  std::unordered_map<std::string, std::vector<size_t>> sample_data_of_sample;
  std::unordered_map<std::string, std::vector<size_t>> annotations_of_sample;
};

// The names of the tables LoadNuScenesTables reads, in reading order.
const std::vector<std::string>& NuScenesTableNames();

// Reads <dataroot>/<version>/<table>.json for every table of NuScenesTableNames(). Errors:
// NotFound naming the directory or the file when the version directory or a table is missing;
// InvalidArgument naming the file and the row for a malformed row, a duplicate token or a
// non-unit quaternion. References between tables are not resolved here (NuScenesTable::Get
// reports dangling ones where they are followed). Peak memory is about one table's JSON tree.
absl::StatusOr<NuScenesTables> LoadNuScenesTables(const std::string& dataroot,
                                                  const std::string& version);

}  // namespace mambabev
