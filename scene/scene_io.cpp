#include "scene/scene_io.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <utility>

#include "absl/strings/str_cat.h"
#include "base/status_macros.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

constexpr char kFormatName[] = "mambabev.scene";

// The conventions object every manifest carries; readers reject any other value.
const std::vector<std::pair<std::string, std::string>>& Conventions() {
  static const auto* const kConventions = new std::vector<std::pair<std::string, std::string>>{
      {"ego_frame", "x_forward_y_left_z_up"},
      {"camera_frame", "x_right_y_down_z_forward"},
      {"poses", "child_to_parent"},
      {"quaternion", "w_x_y_z"},
      {"units", "m_s_rad_us"},
  };
  return *kConventions;
}

// ---------------------------------------------------------------------------------------------
// JSON -> Scene (types only).

absl::StatusOr<Pose> ParsePose(const JsonCursor& c) {
  Pose pose;
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("translation", 3, pose.translation.data()));
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("rotation", 4, pose.rotation.data()));
  return pose;
}

// An array of `rows` arrays of `cols` finite numbers, row-major into out.
absl::Status ParseMatrix(const JsonCursor& c, size_t rows, size_t cols, double* out) {
  const std::string what = absl::StrCat("expected ", rows, "x", cols, " numbers");
  if (!c.value().is_array() || c.value().size() != rows) return c.Error(what);
  for (size_t r = 0; r < rows; ++r) {
    if (!c.Element(r).Numbers(cols, out + r * cols).ok()) return c.Error(what);
  }
  return absl::OkStatus();
}

// [vx, vy] of finite numbers, or [null, null] for "unknown" (NaN).
absl::StatusOr<Vec2> ParseVelocity(const JsonCursor& c) {
  const Json& v = c.value();
  if (v.is_array() && v.size() == 2 && v[0].is_null() && v[1].is_null()) {
    return Vec2{std::nan(""), std::nan("")};
  }
  Vec2 out;
  if (!c.Numbers(2, out.data()).ok()) {
    return c.Error("expected 2 finite numbers, or [null, null] when unknown");
  }
  return out;
}

absl::StatusOr<FutureTrajectory> ParseFuture(const JsonCursor& c, bool allow_yaw) {
  FutureTrajectory f;
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor xy, c.Field("xy"));
  MAMBABEV_RETURN_IF_ERROR(ParseMatrix(xy, kFutureSteps, 2, f.xy[0].data()));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor valid, c.Field("valid"));
  MAMBABEV_RETURN_IF_ERROR(valid.ArraySize(kFutureSteps).status());
  for (int t = 0; t < kFutureSteps; ++t) {
    MAMBABEV_ASSIGN_OR_RETURN(f.valid[t], valid.Element(t).Bool());
  }
  MAMBABEV_ASSIGN_OR_RETURN(std::optional<JsonCursor> yaw, c.OptionalField("yaw_ego"));
  if (yaw.has_value()) {
    if (!allow_yaw) return yaw->Error("not allowed here (agents only)");
    std::array<double, kFutureSteps> y{};
    MAMBABEV_RETURN_IF_ERROR(yaw->Numbers(kFutureSteps, y.data()));
    f.yaw_ego = y;
  }
  return f;
}

absl::StatusOr<int> ParsePointCount(const JsonCursor& box, const char* key) {
  MAMBABEV_ASSIGN_OR_RETURN(std::optional<JsonCursor> f, box.OptionalField(key));
  if (!f.has_value()) return -1;
  MAMBABEV_ASSIGN_OR_RETURN(int64_t n, f->Integer());
  if (n < -1 || n > 100000000) return f->Error("expected an integer >= -1 (-1: unknown)");
  return static_cast<int>(n);
}

absl::StatusOr<GroundTruthBox> ParseBox(const JsonCursor& c) {
  GroundTruthBox b;
  MAMBABEV_RETURN_IF_ERROR(c.ExpectObject());
  MAMBABEV_ASSIGN_OR_RETURN(b.class_name, c.StringField("class_name"));
  MAMBABEV_ASSIGN_OR_RETURN(b.instance_id, c.StringField("instance_id"));
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("center_global", 3, b.center_global.data()));
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("center_ego", 3, b.center_ego.data()));
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("size_wlh", 3, b.size_wlh.data()));
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("rotation_global", 4, b.rotation_global.data()));
  MAMBABEV_ASSIGN_OR_RETURN(b.yaw_ego, c.NumberField("yaw_ego"));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor vg, c.Field("velocity_global"));
  MAMBABEV_ASSIGN_OR_RETURN(b.velocity_global, ParseVelocity(vg));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor ve, c.Field("velocity_ego"));
  MAMBABEV_ASSIGN_OR_RETURN(b.velocity_ego, ParseVelocity(ve));
  MAMBABEV_ASSIGN_OR_RETURN(b.attribute_name, c.StringField("attribute_name"));
  MAMBABEV_ASSIGN_OR_RETURN(b.num_lidar_pts, ParsePointCount(c, "num_lidar_pts"));
  MAMBABEV_ASSIGN_OR_RETURN(b.num_radar_pts, ParsePointCount(c, "num_radar_pts"));
  MAMBABEV_ASSIGN_OR_RETURN(std::optional<JsonCursor> future, c.OptionalField("future"));
  if (future.has_value()) {
    MAMBABEV_ASSIGN_OR_RETURN(b.future, ParseFuture(*future, /*allow_yaw=*/true));
  }
  return b;
}

absl::StatusOr<RackBox> ParseRack(const JsonCursor& c) {
  RackBox r;
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("center_global", 3, r.center_global.data()));
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("size_wlh", 3, r.size_wlh.data()));
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("rotation_global", 4, r.rotation_global.data()));
  return r;
}

absl::StatusOr<GroundTruth> ParseGroundTruth(const JsonCursor& c) {
  GroundTruth gt;
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor boxes, c.Field("boxes"));
  MAMBABEV_ASSIGN_OR_RETURN(size_t n, boxes.ArraySize());
  for (size_t i = 0; i < n; ++i) {
    MAMBABEV_ASSIGN_OR_RETURN(GroundTruthBox b, ParseBox(boxes.Element(i)));
    gt.boxes.push_back(std::move(b));
  }
  MAMBABEV_ASSIGN_OR_RETURN(std::optional<JsonCursor> ego, c.OptionalField("ego_future"));
  if (ego.has_value()) {
    MAMBABEV_ASSIGN_OR_RETURN(gt.ego_future, ParseFuture(*ego, /*allow_yaw=*/false));
  }
  MAMBABEV_ASSIGN_OR_RETURN(std::optional<JsonCursor> racks, c.OptionalField("bicycle_racks"));
  if (racks.has_value()) {
    MAMBABEV_ASSIGN_OR_RETURN(size_t nr, racks->ArraySize());
    for (size_t i = 0; i < nr; ++i) {
      MAMBABEV_ASSIGN_OR_RETURN(RackBox r, ParseRack(racks->Element(i)));
      gt.bicycle_racks.push_back(r);
    }
  }
  return gt;
}

absl::StatusOr<CameraFrame> ParseCamera(const JsonCursor& c) {
  CameraFrame cam;
  MAMBABEV_ASSIGN_OR_RETURN(cam.name, c.StringField("name"));
  MAMBABEV_ASSIGN_OR_RETURN(cam.image_path, c.StringField("image"));
  MAMBABEV_ASSIGN_OR_RETURN(int64_t w, c.IntegerField("width"));
  MAMBABEV_ASSIGN_OR_RETURN(int64_t h, c.IntegerField("height"));
  if (w <= 0 || h <= 0 || w > 100000 || h > 100000) {
    return c.Error(absl::StrCat("width/height: expected positive pixel counts, got ", w, "x", h));
  }
  cam.width = static_cast<int>(w);
  cam.height = static_cast<int>(h);
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor k, c.Field("intrinsics"));
  MAMBABEV_RETURN_IF_ERROR(ParseMatrix(k, 3, 3, cam.intrinsics.data()));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor pose, c.Field("camera_to_ego"));
  MAMBABEV_ASSIGN_OR_RETURN(cam.camera_to_ego, ParsePose(pose));
  return cam;
}

absl::StatusOr<CanBusSample> ParseCan(const JsonCursor& c) {
  CanBusSample can;
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("velocity_mps", 3, can.velocity_mps.data()));
  MAMBABEV_RETURN_IF_ERROR(c.NumbersField("acceleration_mps2", 3, can.acceleration_mps2.data()));
  MAMBABEV_ASSIGN_OR_RETURN(can.yaw_rate_radps, c.NumberField("yaw_rate_radps"));
  return can;
}

absl::StatusOr<Frame> ParseFrame(const JsonCursor& c) {
  Frame f;
  MAMBABEV_RETURN_IF_ERROR(c.ExpectObject());
  MAMBABEV_ASSIGN_OR_RETURN(f.sample_token, c.StringField("sample_token"));
  MAMBABEV_ASSIGN_OR_RETURN(f.timestamp_us, c.IntegerField("timestamp_us"));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor pose, c.Field("ego_pose"));
  MAMBABEV_ASSIGN_OR_RETURN(f.ego_pose, ParsePose(pose));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor cams, c.Field("cameras"));
  MAMBABEV_ASSIGN_OR_RETURN(size_t ncam, cams.ArraySize());
  for (size_t j = 0; j < ncam; ++j) {
    MAMBABEV_ASSIGN_OR_RETURN(CameraFrame cam, ParseCamera(cams.Element(j)));
    f.cameras.push_back(std::move(cam));
  }
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor can, c.Field("can"));
  MAMBABEV_ASSIGN_OR_RETURN(f.can, ParseCan(can));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor command, c.Field("command"));
  MAMBABEV_ASSIGN_OR_RETURN(int64_t cmd, command.Integer());
  if (cmd < 0 || cmd > 2) {
    return command.Error(
        absl::StrCat("expected 0 (turn right), 1 (turn left) or 2 (go straight), got ", cmd));
  }
  f.command = static_cast<DrivingCommand>(cmd);
  MAMBABEV_ASSIGN_OR_RETURN(std::optional<JsonCursor> gt, c.OptionalField("ground_truth"));
  if (gt.has_value()) {
    MAMBABEV_ASSIGN_OR_RETURN(f.ground_truth, ParseGroundTruth(*gt));
  }
  return f;
}

absl::Status CheckHeader(const JsonCursor& root) {
  MAMBABEV_RETURN_IF_ERROR(root.ExpectFormat(kFormatName, kSceneFormatVersion));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor conv, root.Field("conventions"));
  for (const auto& [key, expected] : Conventions()) {
    MAMBABEV_ASSIGN_OR_RETURN(JsonCursor field, conv.Field(key));
    MAMBABEV_ASSIGN_OR_RETURN(std::string got, field.String());
    if (got != expected) {
      return field.Error(absl::StrCat("expected \"", expected, "\", got \"", got, "\""));
    }
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------------------------------------
// Semantic validation.

class Validator {
 public:
  Validator(std::string file, std::string scene_dir, const SceneCheckOptions& options)
      : file_(std::move(file)), scene_dir_(std::move(scene_dir)), options_(options) {}

  absl::Status Error(const std::string& path, const std::string& what) const {
    return absl::InvalidArgumentError(absl::StrCat(file_, ": ", path, ": ", what));
  }

  absl::Status CheckQuaternion(const std::string& path, const Quat& q) const {
    const double n = Norm(q);
    if (!std::isfinite(n) || std::fabs(n - 1.0) > kUnitQuaternionTolerance) {
      return Error(path, absl::StrCat("not a unit quaternion (norm ", n, ")"));
    }
    return absl::OkStatus();
  }

  absl::Status CheckSize(const std::string& path, const Vec3& size) const {
    for (double s : size) {
      if (!(s > 0.0)) return Error(path, absl::StrCat("sizes must be > 0, got ", s));
    }
    return absl::OkStatus();
  }

  absl::Status CheckFuture(const std::string& path, const FutureTrajectory& f) const {
    for (int t = 1; t < kFutureSteps; ++t) {
      if (f.valid[t] && !f.valid[t - 1]) {
        return Error(path + ".valid", "must be a prefix mask (valid steps first)");
      }
    }
    return absl::OkStatus();
  }

  absl::Status CheckCamera(const std::string& path, const CameraFrame& cam,
                           const std::string& expected_name) const {
    if (cam.name != expected_name) {
      return Error(path + ".name", absl::StrCat("expected \"", expected_name,
                                                "\" (the scene's "
                                                "camera list order), got \"",
                                                cam.name, "\""));
    }
    const fs::path rel(cam.image_path);
    if (cam.image_path.empty() || rel.is_absolute() ||
        cam.image_path.find("..") != std::string::npos) {
      return Error(path + ".image", "expected a relative path inside the scene directory");
    }
    const auto& k = cam.intrinsics;
    if (!(k[0] > 0.0) || !(k[4] > 0.0) || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0) {
      return Error(path + ".intrinsics", "expected fx > 0, fy > 0 and last row [0, 0, 1]");
    }
    MAMBABEV_RETURN_IF_ERROR(
        CheckQuaternion(path + ".camera_to_ego.rotation", cam.camera_to_ego.rotation));
    if (options_.check_images && !fs::is_regular_file(fs::path(scene_dir_) / rel)) {
      return absl::NotFoundError(absl::StrCat(
          file_, ": ", path, ".image: file not found: ", (fs::path(scene_dir_) / rel).string()));
    }
    return absl::OkStatus();
  }

  absl::Status CheckBox(const std::string& path, const GroundTruthBox& b, const Pose& ego) const {
    if (DetectionClassIndex(b.class_name) < 0) {
      return Error(path + ".class_name", absl::StrCat("unknown class \"", b.class_name,
                                                      "\" (expected a nuScenes detection class)"));
    }
    MAMBABEV_RETURN_IF_ERROR(CheckSize(path + ".size_wlh", b.size_wlh));
    MAMBABEV_RETURN_IF_ERROR(CheckQuaternion(path + ".rotation_global", b.rotation_global));
    if (!IsKnownAttribute(b.attribute_name)) {
      return Error(path + ".attribute_name",
                   absl::StrCat("unknown attribute \"", b.attribute_name, "\""));
    }
    const Vec3 ego_c = InverseTransformPoint(ego, b.center_global);
    for (int a = 0; a < 3; ++a) {
      if (std::fabs(ego_c[a] - b.center_ego[a]) > kEgoFrameTolerance) {
        return Error(path + ".center_ego",
                     absl::StrCat("disagrees with center_global and the ego "
                                  "pose (axis ",
                                  a, ": ", b.center_ego[a], " vs ", ego_c[a], ")"));
      }
    }
    const double yaw = QuaternionYaw(Multiply(Conjugate(ego.rotation), b.rotation_global));
    if (std::fabs(AngleDiff(yaw, b.yaw_ego, 2 * M_PI)) > kEgoFrameTolerance) {
      return Error(path + ".yaw_ego", absl::StrCat("disagrees with rotation_global and the ego "
                                                   "pose (",
                                                   b.yaw_ego, " vs ", yaw, ")"));
    }
    MAMBABEV_RETURN_IF_ERROR(CheckVelocity(path, b, ego));
    if (b.future.has_value())
      MAMBABEV_RETURN_IF_ERROR(CheckFuture(path + ".future", *b.future));
    return absl::OkStatus();
  }

  absl::Status CheckVelocity(const std::string& path, const GroundTruthBox& b,
                             const Pose& ego) const {
    const bool global_nan = std::isnan(b.velocity_global[0]);
    const bool ego_nan = std::isnan(b.velocity_ego[0]);
    if (global_nan != ego_nan) {
      return Error(path + ".velocity_ego", "must be unknown exactly when velocity_global is");
    }
    if (global_nan) return absl::OkStatus();
    const Vec3 v =
        Rotate(Conjugate(ego.rotation), {b.velocity_global[0], b.velocity_global[1], 0.0});
    if (std::fabs(v[0] - b.velocity_ego[0]) > kEgoFrameTolerance ||
        std::fabs(v[1] - b.velocity_ego[1]) > kEgoFrameTolerance) {
      return Error(path + ".velocity_ego", absl::StrCat("disagrees with velocity_global and the "
                                                        "ego pose ([",
                                                        b.velocity_ego[0], ", ", b.velocity_ego[1],
                                                        "] vs [", v[0], ", ", v[1], "])"));
    }
    return absl::OkStatus();
  }

  absl::Status CheckGroundTruth(const std::string& path, const GroundTruth& gt,
                                const Pose& ego) const {
    for (size_t i = 0; i < gt.boxes.size(); ++i) {
      MAMBABEV_RETURN_IF_ERROR(CheckBox(absl::StrCat(path, ".boxes[", i, "]"), gt.boxes[i], ego));
    }
    if (gt.ego_future.has_value()) {
      MAMBABEV_RETURN_IF_ERROR(CheckFuture(path + ".ego_future", *gt.ego_future));
    }
    for (size_t i = 0; i < gt.bicycle_racks.size(); ++i) {
      const std::string p = absl::StrCat(path, ".bicycle_racks[", i, "]");
      MAMBABEV_RETURN_IF_ERROR(CheckSize(p + ".size_wlh", gt.bicycle_racks[i].size_wlh));
      MAMBABEV_RETURN_IF_ERROR(
          CheckQuaternion(p + ".rotation_global", gt.bicycle_racks[i].rotation_global));
    }
    return absl::OkStatus();
  }

  absl::Status CheckScene(const Scene& scene) const {
    if (scene.name.empty()) return Error("name", "must not be empty");
    if (scene.cameras.empty()) return Error("cameras", "expected at least one camera name");
    std::set<std::string> names(scene.cameras.begin(), scene.cameras.end());
    if (names.size() != scene.cameras.size() || names.count("")) {
      return Error("cameras", "camera names must be unique and non-empty");
    }
    if (scene.frames.empty()) return Error("frames", "expected at least one frame");
    std::set<std::string> tokens;
    for (size_t i = 0; i < scene.frames.size(); ++i) {
      const Frame& f = scene.frames[i];
      const std::string p = absl::StrCat("frames[", i, "]");
      if (f.sample_token.empty()) return Error(p + ".sample_token", "must not be empty");
      if (!tokens.insert(f.sample_token).second) {
        return Error(p + ".sample_token", absl::StrCat("duplicate token \"", f.sample_token, "\""));
      }
      if (i > 0 && f.timestamp_us <= scene.frames[i - 1].timestamp_us) {
        return Error(p + ".timestamp_us",
                     absl::StrCat(f.timestamp_us, " is not after frames[", i - 1, "] (",
                                  scene.frames[i - 1].timestamp_us, ")"));
      }
      MAMBABEV_RETURN_IF_ERROR(CheckQuaternion(p + ".ego_pose.rotation", f.ego_pose.rotation));
      if (f.cameras.size() != scene.cameras.size()) {
        return Error(p + ".cameras", absl::StrCat("expected ", scene.cameras.size(),
                                                  " cameras, got ", f.cameras.size()));
      }
      for (size_t j = 0; j < f.cameras.size(); ++j) {
        MAMBABEV_RETURN_IF_ERROR(
            CheckCamera(absl::StrCat(p, ".cameras[", j, "]"), f.cameras[j], scene.cameras[j]));
      }
      if (f.ground_truth.has_value()) {
        MAMBABEV_RETURN_IF_ERROR(
            CheckGroundTruth(p + ".ground_truth", *f.ground_truth, f.ego_pose));
      }
    }
    return absl::OkStatus();
  }

 private:
  std::string file_;
  std::string scene_dir_;
  SceneCheckOptions options_;
};

// ---------------------------------------------------------------------------------------------
// Scene -> JSON.

Json PoseToJson(const Pose& p) {
  return Json{{"translation", p.translation}, {"rotation", p.rotation}};
}

Json FutureToJson(const FutureTrajectory& f) {
  Json xy = Json::array();
  for (const Vec2& p : f.xy) xy.push_back(p);
  Json j{{"xy", xy}, {"valid", f.valid}};
  if (f.yaw_ego.has_value()) j["yaw_ego"] = *f.yaw_ego;
  return j;
}

Json BoxToJson(const GroundTruthBox& b) {
  Json j{{"class_name", b.class_name},
         {"instance_id", b.instance_id},
         {"center_global", b.center_global},
         {"center_ego", b.center_ego},
         {"size_wlh", b.size_wlh},
         {"rotation_global", b.rotation_global},
         {"yaw_ego", b.yaw_ego},
         {"velocity_global", b.velocity_global},  // NaN is written as null
         {"velocity_ego", b.velocity_ego},
         {"attribute_name", b.attribute_name},
         {"num_lidar_pts", b.num_lidar_pts},
         {"num_radar_pts", b.num_radar_pts}};
  if (b.future.has_value()) j["future"] = FutureToJson(*b.future);
  return j;
}

Json GroundTruthToJson(const GroundTruth& gt) {
  Json boxes = Json::array();
  for (const GroundTruthBox& b : gt.boxes) boxes.push_back(BoxToJson(b));
  Json racks = Json::array();
  for (const RackBox& r : gt.bicycle_racks) {
    racks.push_back(Json{{"center_global", r.center_global},
                         {"size_wlh", r.size_wlh},
                         {"rotation_global", r.rotation_global}});
  }
  Json j{{"boxes", boxes}};
  if (gt.ego_future.has_value()) j["ego_future"] = FutureToJson(*gt.ego_future);
  j["bicycle_racks"] = racks;
  return j;
}

Json CameraToJson(const CameraFrame& c) {
  const auto& k = c.intrinsics;
  Json intr = Json::array({Json::array({k[0], k[1], k[2]}), Json::array({k[3], k[4], k[5]}),
                           Json::array({k[6], k[7], k[8]})});
  return Json{{"name", c.name},     {"image", c.image_path},
              {"width", c.width},   {"height", c.height},
              {"intrinsics", intr}, {"camera_to_ego", PoseToJson(c.camera_to_ego)}};
}

Json FrameToJson(const Frame& f) {
  Json cams = Json::array();
  for (const CameraFrame& c : f.cameras) cams.push_back(CameraToJson(c));
  Json j{{"sample_token", f.sample_token},
         {"timestamp_us", f.timestamp_us},
         {"ego_pose", PoseToJson(f.ego_pose)},
         {"cameras", cams},
         {"can", Json{{"velocity_mps", f.can.velocity_mps},
                      {"acceleration_mps2", f.can.acceleration_mps2},
                      {"yaw_rate_radps", f.can.yaw_rate_radps}}},
         {"command", static_cast<int>(f.command)}};
  if (f.ground_truth.has_value()) j["ground_truth"] = GroundTruthToJson(*f.ground_truth);
  return j;
}

std::string ManifestPath(const std::string& scene_dir) {
  return (fs::path(scene_dir) / kSceneManifestName).string();
}

}  // namespace

const std::array<std::string, kNumDetectionClasses>& DetectionClassNames() {
  static const auto* const kNames = new std::array<std::string, kNumDetectionClasses>{
      "car",        "truck",      "bus",     "trailer",      "construction_vehicle",
      "pedestrian", "motorcycle", "bicycle", "traffic_cone", "barrier"};
  return *kNames;
}

int DetectionClassIndex(const std::string& name) {
  const auto& names = DetectionClassNames();
  for (int i = 0; i < kNumDetectionClasses; ++i) {
    if (names[i] == name) return i;
  }
  return -1;
}

const std::vector<std::string>& AttributeNames() {
  static const auto* const kNames =
      new std::vector<std::string>{"pedestrian.moving",   "pedestrian.sitting_lying_down",
                                   "pedestrian.standing", "cycle.with_rider",
                                   "cycle.without_rider", "vehicle.moving",
                                   "vehicle.parked",      "vehicle.stopped"};
  return *kNames;
}

bool IsKnownAttribute(const std::string& name) {
  if (name.empty()) return true;
  for (const std::string& n : AttributeNames()) {
    if (n == name) return true;
  }
  return false;
}

int FutureTrajectory::NumValid() const {
  int n = 0;
  for (bool v : valid) n += v ? 1 : 0;
  return n;
}

int GroundTruthBox::NumPoints() const {
  if (num_lidar_pts < 0 && num_radar_pts < 0) return -1;
  return std::max(num_lidar_pts, 0) + std::max(num_radar_pts, 0);
}

Json SceneToJson(const Scene& scene) {
  Json conv = Json::object();
  for (const auto& [key, value] : Conventions()) conv[key] = value;
  Json frames = Json::array();
  for (const Frame& f : scene.frames) frames.push_back(FrameToJson(f));
  return Json{{"format", kFormatName}, {"format_version", kSceneFormatVersion},
              {"name", scene.name},    {"description", scene.description},
              {"conventions", conv},   {"cameras", scene.cameras},
              {"frames", frames}};
}

absl::StatusOr<Scene> SceneFromJson(const Json& doc, const std::string& file) {
  const JsonCursor root(doc, file);
  MAMBABEV_RETURN_IF_ERROR(root.ExpectObject());
  MAMBABEV_RETURN_IF_ERROR(CheckHeader(root));
  Scene scene;
  MAMBABEV_ASSIGN_OR_RETURN(scene.name, root.StringField("name"));
  MAMBABEV_ASSIGN_OR_RETURN(scene.description, root.StringField("description"));
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor cams, root.Field("cameras"));
  MAMBABEV_ASSIGN_OR_RETURN(size_t ncam, cams.ArraySize());
  for (size_t j = 0; j < ncam; ++j) {
    MAMBABEV_ASSIGN_OR_RETURN(std::string name, cams.Element(j).String());
    scene.cameras.push_back(std::move(name));
  }
  MAMBABEV_ASSIGN_OR_RETURN(JsonCursor frames, root.Field("frames"));
  MAMBABEV_ASSIGN_OR_RETURN(size_t nf, frames.ArraySize());
  for (size_t i = 0; i < nf; ++i) {
    MAMBABEV_ASSIGN_OR_RETURN(Frame f, ParseFrame(frames.Element(i)));
    scene.frames.push_back(std::move(f));
  }
  return scene;
}

absl::Status ValidateScene(const Scene& scene, const std::string& scene_dir,
                           const SceneCheckOptions& options) {
  return Validator(ManifestPath(scene_dir), scene_dir, options).CheckScene(scene);
}

absl::StatusOr<Scene> ReadScene(const std::string& scene_dir, const SceneCheckOptions& options) {
  const std::string file = ManifestPath(scene_dir);
  MAMBABEV_ASSIGN_OR_RETURN(Json doc, ParseJsonFile(file));
  MAMBABEV_ASSIGN_OR_RETURN(Scene scene, SceneFromJson(doc, file));
  MAMBABEV_RETURN_IF_ERROR(ValidateScene(scene, scene_dir, options));
  return scene;
}

absl::Status WriteScene(const Scene& scene, const std::string& scene_dir) {
  MAMBABEV_RETURN_IF_ERROR(ValidateScene(scene, scene_dir, {/*check_images=*/false}));
  std::error_code ec;
  fs::create_directories(scene_dir, ec);
  if (ec) {
    return absl::PermissionDeniedError(
        absl::StrCat(scene_dir, ": cannot create directory: ", ec.message()));
  }
  const std::string file = ManifestPath(scene_dir);
  const std::string tmp = file + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    out << SceneToJson(scene).dump(1) << "\n";
    if (!out) return absl::InternalError(absl::StrCat(tmp, ": write failed"));
  }
  fs::rename(tmp, file, ec);
  if (ec) return absl::InternalError(absl::StrCat(file, ": rename failed: ", ec.message()));
  return absl::OkStatus();
}

absl::StatusOr<std::vector<std::string>> FindSceneDirs(const std::vector<std::string>& paths) {
  std::vector<std::string> dirs;
  for (const std::string& path : paths) {
    if (fs::is_regular_file(fs::path(path) / kSceneManifestName)) {
      dirs.push_back(path);
      continue;
    }
    std::vector<std::string> found;
    std::error_code ec;
    if (fs::is_directory(path, ec)) {
      for (const auto& entry : fs::directory_iterator(path, ec)) {
        if (entry.is_directory() && fs::is_regular_file(entry.path() / kSceneManifestName)) {
          found.push_back(entry.path().string());
        }
      }
    }
    if (found.empty()) {
      return absl::NotFoundError(
          absl::StrCat(path, ": no scene.json in it or in its sub-directories"));
    }
    std::sort(found.begin(), found.end());
    dirs.insert(dirs.end(), found.begin(), found.end());
  }
  return dirs;
}

}  // namespace mambabev
