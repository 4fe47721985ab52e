#include "scene/nuscenes_tables.h"

#include <cmath>
#include <filesystem>
#include <functional>
#include <unordered_set>

#include "base/status_macros.h"
#include "scene/json_cursor.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

absl::StatusOr<Quat> ParseUnitQuaternion(const JsonCursor& row, absl::string_view key) {
  Quat q;
  MAMBABEV_RETURN_IF_ERROR(row.NumbersField(key, 4, q.data()));
  const double n = Norm(q);
  if (std::fabs(n - 1.0) > kUnitQuaternionTolerance) {
    MAMBABEV_ASSIGN_OR_RETURN(JsonCursor field, row.Field(key));
    return field.Error(absl::StrCat("not a unit quaternion (norm ", n, ")"));
  }
  return q;
}

absl::StatusOr<Pose> ParsePose(const JsonCursor& row) {
  Pose pose;
  MAMBABEV_RETURN_IF_ERROR(row.NumbersField("translation", 3, pose.translation.data()));
  MAMBABEV_ASSIGN_OR_RETURN(pose.rotation, ParseUnitQuaternion(row, "rotation"));
  return pose;
}

absl::StatusOr<int> ParseCount(const JsonCursor& row, absl::string_view key) {
  MAMBABEV_ASSIGN_OR_RETURN(int64_t n, row.IntegerField(key));
  if (n < 0 || n > 100000000) {
    MAMBABEV_ASSIGN_OR_RETURN(JsonCursor field, row.Field(key));
    return field.Error(absl::StrCat("expected a count >= 0, got ", n));
  }
  return static_cast<int>(n);
}

absl::StatusOr<NuScenesScene> ParseScene(const JsonCursor& row) {
  NuScenesScene s;
  MAMBABEV_ASSIGN_OR_RETURN(s.token, row.StringField("token"));
  MAMBABEV_ASSIGN_OR_RETURN(s.name, row.StringField("name"));
  MAMBABEV_ASSIGN_OR_RETURN(s.description, row.StringField("description"));
  MAMBABEV_ASSIGN_OR_RETURN(s.first_sample_token, row.StringField("first_sample_token"));
  return s;
}

absl::StatusOr<NuScenesSample> ParseSample(const JsonCursor& row) {
  NuScenesSample s;
  MAMBABEV_ASSIGN_OR_RETURN(s.token, row.StringField("token"));
  MAMBABEV_ASSIGN_OR_RETURN(s.timestamp_us, row.IntegerField("timestamp"));
  MAMBABEV_ASSIGN_OR_RETURN(s.prev, row.StringField("prev"));
  MAMBABEV_ASSIGN_OR_RETURN(s.next, row.StringField("next"));
  MAMBABEV_ASSIGN_OR_RETURN(s.scene_token, row.StringField("scene_token"));
  return s;
}

absl::StatusOr<NuScenesSampleData> ParseSampleData(const JsonCursor& row) {
  NuScenesSampleData d;
  MAMBABEV_ASSIGN_OR_RETURN(d.token, row.StringField("token"));
  MAMBABEV_ASSIGN_OR_RETURN(d.sample_token, row.StringField("sample_token"));
  MAMBABEV_ASSIGN_OR_RETURN(d.ego_pose_token, row.StringField("ego_pose_token"));
  MAMBABEV_ASSIGN_OR_RETURN(d.calibrated_sensor_token, row.StringField("calibrated_sensor_token"));
  MAMBABEV_ASSIGN_OR_RETURN(d.timestamp_us, row.IntegerField("timestamp"));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor key_frame, row.Field("is_key_frame"));
  MAMBABEV_ASSIGN_OR_RETURN(d.is_key_frame, key_frame.Bool());
  MAMBABEV_ASSIGN_OR_RETURN(d.filename, row.StringField("filename"));
  MAMBABEV_ASSIGN_OR_RETURN(d.width, ParseCount(row, "width"));
  MAMBABEV_ASSIGN_OR_RETURN(d.height, ParseCount(row, "height"));
  return d;
}

absl::StatusOr<NuScenesCalibratedSensor> ParseCalibratedSensor(const JsonCursor& row) {
  NuScenesCalibratedSensor c;
  MAMBABEV_ASSIGN_OR_RETURN(c.token, row.StringField("token"));
  MAMBABEV_ASSIGN_OR_RETURN(c.sensor_token, row.StringField("sensor_token"));
  MAMBABEV_ASSIGN_OR_RETURN(c.sensor_to_ego, ParsePose(row));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor k, row.Field("camera_intrinsic"));
  MAMBABEV_ASSIGN_OR_RETURN(size_t rows, k.ArraySize());
  if (rows == 0) return c;  // not a camera
  if (rows != 3) return k.Error("expected [] or 3x3 numbers");
  std::array<double, 9> m{};
  for (size_t r = 0; r < 3; ++r) {
    if (!k.Element(r).Numbers(3, m.data() + 3 * r).ok()) {
      return k.Error("expected [] or 3x3 numbers");
    }
  }
  c.camera_intrinsic = m;
  return c;
}

absl::StatusOr<NuScenesSensor> ParseSensor(const JsonCursor& row) {
  NuScenesSensor s;
  MAMBABEV_ASSIGN_OR_RETURN(s.token, row.StringField("token"));
  MAMBABEV_ASSIGN_OR_RETURN(s.channel, row.StringField("channel"));
  MAMBABEV_ASSIGN_OR_RETURN(s.modality, row.StringField("modality"));
  return s;
}

absl::StatusOr<NuScenesEgoPose> ParseEgoPose(const JsonCursor& row) {
  NuScenesEgoPose p;
  MAMBABEV_ASSIGN_OR_RETURN(p.token, row.StringField("token"));
  MAMBABEV_ASSIGN_OR_RETURN(p.timestamp_us, row.IntegerField("timestamp"));
  MAMBABEV_ASSIGN_OR_RETURN(p.ego_to_global, ParsePose(row));
  return p;
}

absl::StatusOr<NuScenesAnnotation> ParseAnnotation(const JsonCursor& row) {
  NuScenesAnnotation a;
  MAMBABEV_ASSIGN_OR_RETURN(a.token, row.StringField("token"));
  MAMBABEV_ASSIGN_OR_RETURN(a.sample_token, row.StringField("sample_token"));
  MAMBABEV_ASSIGN_OR_RETURN(a.instance_token, row.StringField("instance_token"));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor attributes, row.Field("attribute_tokens"));
  MAMBABEV_ASSIGN_OR_RETURN(size_t n, attributes.ArraySize());
  for (size_t i = 0; i < n; ++i) {
    MAMBABEV_ASSIGN_OR_RETURN(std::string t, attributes.Element(i).String());
    a.attribute_tokens.push_back(std::move(t));
  }
  MAMBABEV_RETURN_IF_ERROR(row.NumbersField("translation", 3, a.translation.data()));
  MAMBABEV_RETURN_IF_ERROR(row.NumbersField("size", 3, a.size_wlh.data()));
  for (double s : a.size_wlh) {
    if (!(s > 0.0)) {
      MAMBABEV_ASSIGN_OR_RETURN(JsonCursor size, row.Field("size"));
      return size.Error(absl::StrCat("sizes must be > 0, got ", s));
    }
  }
  MAMBABEV_ASSIGN_OR_RETURN(a.rotation, ParseUnitQuaternion(row, "rotation"));
  MAMBABEV_ASSIGN_OR_RETURN(a.prev, row.StringField("prev"));
  MAMBABEV_ASSIGN_OR_RETURN(a.next, row.StringField("next"));
  MAMBABEV_ASSIGN_OR_RETURN(a.num_lidar_pts, ParseCount(row, "num_lidar_pts"));
  MAMBABEV_ASSIGN_OR_RETURN(a.num_radar_pts, ParseCount(row, "num_radar_pts"));
  return a;
}

absl::StatusOr<NuScenesInstance> ParseInstance(const JsonCursor& row) {
  NuScenesInstance i;
  MAMBABEV_ASSIGN_OR_RETURN(i.token, row.StringField("token"));
  MAMBABEV_ASSIGN_OR_RETURN(i.category_token, row.StringField("category_token"));
  return i;
}

absl::StatusOr<NuScenesNamedRow> ParseNamedRow(const JsonCursor& row) {
  NuScenesNamedRow r;
  MAMBABEV_ASSIGN_OR_RETURN(r.token, row.StringField("token"));
  MAMBABEV_ASSIGN_OR_RETURN(r.name, row.StringField("name"));
  return r;
}

// Reads <dir>/<name>.json, an array of rows; rows for which `keep` returns false are dropped
// after parsing (and after the duplicate-token check).
template <typename Row>
absl::StatusOr<NuScenesTable<Row>> LoadTable(
    const fs::path& dir, const std::string& name, absl::StatusOr<Row> (*parse)(const JsonCursor&),
    const std::function<bool(const Row&)>& keep = nullptr) {
  const std::string file = (dir / (name + ".json")).string();
  if (!fs::is_regular_file(file)) {
    return absl::NotFoundError(absl::StrCat(file, ": missing nuScenes table \"", name, "\""));
  }
  MAMBABEV_ASSIGN_OR_RETURN(const Json doc, ParseJsonFile(file));
  const JsonCursor root(doc, file);
  MAMBABEV_ASSIGN_OR_RETURN(const size_t n, root.ArraySize());
  std::vector<Row> rows;
  std::unordered_map<std::string, size_t> first_row;
  for (size_t i = 0; i < n; ++i) {
    const JsonCursor element = root.Element(i);
    MAMBABEV_ASSIGN_OR_RETURN(Row row, parse(element));
    const auto [it, inserted] = first_row.emplace(row.token, i);
    if (!inserted) {
      return element.Error(
          absl::StrCat("token: duplicate token \"", row.token, "\" (also [", it->second, "])"));
    }
    if (!keep || keep(row)) rows.push_back(std::move(row));
  }
  return NuScenesTable<Row>(name, file, std::move(rows));
}

void IndexBySample(NuScenesTables* t) {
  const std::vector<NuScenesSampleData>& data = t->sample_data.rows();
  for (size_t i = 0; i < data.size(); ++i) {
    t->sample_data_of_sample[data[i].sample_token].push_back(i);
  }
  const std::vector<NuScenesAnnotation>& anns = t->sample_annotation.rows();
  for (size_t i = 0; i < anns.size(); ++i) {
    t->annotations_of_sample[anns[i].sample_token].push_back(i);
  }
}

}  // namespace

const std::vector<std::string>& NuScenesTableNames() {
  static const auto* const kNames =
      new std::vector<std::string>{"scene",    "sample",   "sample_data",       "calibrated_sensor",
                                   "sensor",   "ego_pose", "sample_annotation", "instance",
                                   "category", "attribute"};
  return *kNames;
}

absl::StatusOr<NuScenesTables> LoadNuScenesTables(const std::string& dataroot,
                                                  const std::string& version) {
  const fs::path dir = fs::path(dataroot) / version;
  if (!fs::is_directory(dir)) {
    return absl::NotFoundError(
        absl::StrCat(dir.string(), ": not a directory (expected the nuScenes tables of version \"",
                     version, "\")"));
  }
  NuScenesTables t;
  MAMBABEV_ASSIGN_OR_RETURN(t.scene, LoadTable(dir, "scene", &ParseScene));
  MAMBABEV_ASSIGN_OR_RETURN(t.sample, LoadTable(dir, "sample", &ParseSample));
  MAMBABEV_ASSIGN_OR_RETURN(
      t.sample_data,
      LoadTable<NuScenesSampleData>(dir, "sample_data", &ParseSampleData,
                                    [](const NuScenesSampleData& d) { return d.is_key_frame; }));
  MAMBABEV_ASSIGN_OR_RETURN(t.calibrated_sensor,
                            LoadTable(dir, "calibrated_sensor", &ParseCalibratedSensor));
  MAMBABEV_ASSIGN_OR_RETURN(t.sensor, LoadTable(dir, "sensor", &ParseSensor));
  std::unordered_set<std::string> keyframe_poses;
  for (const NuScenesSampleData& d : t.sample_data.rows()) keyframe_poses.insert(d.ego_pose_token);
  MAMBABEV_ASSIGN_OR_RETURN(
      t.ego_pose,
      LoadTable<NuScenesEgoPose>(dir, "ego_pose", &ParseEgoPose, [&](const NuScenesEgoPose& p) {
        return keyframe_poses.count(p.token) > 0;
      }));
  MAMBABEV_ASSIGN_OR_RETURN(t.sample_annotation,
                            LoadTable(dir, "sample_annotation", &ParseAnnotation));
  MAMBABEV_ASSIGN_OR_RETURN(t.instance, LoadTable(dir, "instance", &ParseInstance));
  MAMBABEV_ASSIGN_OR_RETURN(t.category, LoadTable(dir, "category", &ParseNamedRow));
  MAMBABEV_ASSIGN_OR_RETURN(t.attribute, LoadTable(dir, "attribute", &ParseNamedRow));
  IndexBySample(&t);
  return t;
}

}  // namespace mambabev
