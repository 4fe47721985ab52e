#include "scene/nuscenes_convert.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>
#include <unordered_map>

#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "base/status_macros.h"
#include "scene/scene_io.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

// VAD's driving-command threshold: lateral displacement (m) at the end of the future.
constexpr double kCommandLateralM = 2.0;

// a * b: maps b's child frame into a's parent frame.
Pose Compose(const Pose& a, const Pose& b) {
  Pose p;
  p.rotation = Normalized(Multiply(a.rotation, b.rotation));
  p.translation = TransformPoint(a, b.translation);
  return p;
}

Pose Inverse(const Pose& p) {
  Pose inv;
  inv.rotation = Conjugate(Normalized(p.rotation));
  const Vec3 t = Rotate(inv.rotation, p.translation);
  inv.translation = {-t[0], -t[1], -t[2]};
  return inv;
}

// A keyframe reading of one sensor with its resolved calibration and ego pose.
struct Keyframe {
  const NuScenesSampleData* data = nullptr;
  const NuScenesCalibratedSensor* calibration = nullptr;
  const NuScenesEgoPose* ego = nullptr;
};

// The sample's keyframe readings by channel (the devkit's sample["data"]).
absl::StatusOr<std::map<std::string, Keyframe>> KeyframesOf(const NuScenesTables& t,
                                                            const NuScenesSample& sample) {
  std::map<std::string, Keyframe> out;
  const auto it = t.sample_data_of_sample.find(sample.token);
  if (it == t.sample_data_of_sample.end()) return out;
  for (size_t index : it->second) {
    const NuScenesSampleData& d = t.sample_data.rows()[index];
    Keyframe k;
    k.data = &d;
    MAMBABEV_ASSIGN_OR_RETURN(
        k.calibration, t.calibrated_sensor.Get(
                           d.calibrated_sensor_token,
                           NuScenesReferrer(t.sample_data, d.token, "calibrated_sensor_token")));
    MAMBABEV_ASSIGN_OR_RETURN(
        k.ego, t.ego_pose.Get(d.ego_pose_token,
                              NuScenesReferrer(t.sample_data, d.token, "ego_pose_token")));
    MAMBABEV_ASSIGN_OR_RETURN(
        const NuScenesSensor* sensor,
        t.sensor.Get(k.calibration->sensor_token,
                     NuScenesReferrer(t.calibrated_sensor, k.calibration->token, "sensor_token")));
    const auto [existing, inserted] = out.emplace(sensor->channel, k);
    if (!inserted) {
      return absl::InvalidArgumentError(absl::StrCat(
          t.sample_data.file(), ": sample \"", sample.token, "\" has two keyframes of ",
          sensor->channel, " (\"", existing->second.data->token, "\", \"", d.token, "\")"));
    }
  }
  return out;
}

absl::StatusOr<Keyframe> RequireChannel(const NuScenesTables& t, const NuScenesSample& sample,
                                        const std::map<std::string, Keyframe>& keyframes,
                                        const std::string& channel) {
  const auto it = keyframes.find(channel);
  if (it == keyframes.end()) {
    return absl::InvalidArgumentError(absl::StrCat(t.sample_data.file(), ": no keyframe of ",
                                                   channel, " for sample \"", sample.token, "\""));
  }
  return it->second;
}

absl::StatusOr<CameraFrame> MakeCamera(const NuScenesTables& t, const std::string& dataroot,
                                       const std::string& channel, const Keyframe& k,
                                       const Pose& frame_ego, int frame_index,
                                       std::vector<SceneImage>* images) {
  const NuScenesSampleData& d = *k.data;
  if (!k.calibration->camera_intrinsic.has_value()) {
    return absl::InvalidArgumentError(absl::StrCat(
        NuScenesReferrer(t.calibrated_sensor, k.calibration->token, "camera_intrinsic"),
        ": empty, but ", channel, " is a camera"));
  }
  if (d.width <= 0 || d.height <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(NuScenesReferrer(t.sample_data, d.token, "width"),
                     ": expected an image size, got ", d.width, "x", d.height));
  }
  const fs::path source = fs::path(dataroot) / d.filename;
  if (d.filename.empty() || !fs::is_regular_file(source)) {
    return absl::NotFoundError(absl::StrCat(source.string(), ": image of sample_data \"", d.token,
                                            "\" (", channel, ") not found"));
  }
  CameraFrame c;
  c.name = channel;
  c.image_path = absl::StrFormat("images/%06d/%s%s", frame_index, channel,
                                 fs::path(d.filename).extension().string());
  c.width = d.width;
  c.height = d.height;
  c.intrinsics = *k.calibration->camera_intrinsic;
  // camera -> ego at the camera's time -> global -> ego at the frame's (LIDAR_TOP) time.
  c.camera_to_ego =
      Compose(Inverse(frame_ego), Compose(k.ego->ego_to_global, k.calibration->sensor_to_ego));
  images->push_back({source.string(), c.image_path});
  return c;
}

absl::StatusOr<std::string> AttributeName(const NuScenesTables& t, const NuScenesAnnotation& a) {
  if (a.attribute_tokens.empty()) return std::string();
  const std::string referrer = NuScenesReferrer(t.sample_annotation, a.token, "attribute_tokens");
  if (a.attribute_tokens.size() > 1) {
    return absl::InvalidArgumentError(
        absl::StrCat(referrer, ": ", a.attribute_tokens.size(),
                     " attributes; the devkit's ground truth allows at most one"));
  }
  MAMBABEV_ASSIGN_OR_RETURN(const NuScenesNamedRow* attribute,
                            t.attribute.Get(a.attribute_tokens[0], referrer));
  if (!IsKnownAttribute(attribute->name)) {
    return absl::InvalidArgumentError(
        absl::StrCat(NuScenesReferrer(t.attribute, attribute->token, "name"),
                     ": unknown attribute \"", attribute->name, "\""));
  }
  return attribute->name;
}

absl::StatusOr<GroundTruthBox> MakeBox(const NuScenesTables& t, const NuScenesAnnotation& a,
                                       const std::string& class_name, const Pose& ego) {
  GroundTruthBox b;
  b.class_name = class_name;
  b.instance_id = a.instance_token;
  b.center_global = a.translation;
  b.center_ego = InverseTransformPoint(ego, a.translation);
  b.size_wlh = a.size_wlh;
  b.rotation_global = a.rotation;
  b.yaw_ego = QuaternionYaw(Multiply(Conjugate(ego.rotation), a.rotation));
  MAMBABEV_ASSIGN_OR_RETURN(b.velocity_global, NuScenesBoxVelocity(t, a));
  if (std::isnan(b.velocity_global[0])) {
    b.velocity_ego = b.velocity_global;
  } else {
    const Vec3 v =
        Rotate(Conjugate(ego.rotation), {b.velocity_global[0], b.velocity_global[1], 0.0});
    b.velocity_ego = {v[0], v[1]};
  }
  MAMBABEV_ASSIGN_OR_RETURN(b.attribute_name, AttributeName(t, a));
  b.num_lidar_pts = a.num_lidar_pts;
  b.num_radar_pts = a.num_radar_pts;
  return b;
}

// Detection boxes and bicycle racks of the sample's annotations, in table order.
absl::StatusOr<GroundTruth> GroundTruthOf(const NuScenesTables& t, const NuScenesSample& sample,
                                          const Pose& ego) {
  GroundTruth gt;
  const auto it = t.annotations_of_sample.find(sample.token);
  if (it == t.annotations_of_sample.end()) return gt;
  for (size_t index : it->second) {
    const NuScenesAnnotation& a = t.sample_annotation.rows()[index];
    MAMBABEV_ASSIGN_OR_RETURN(
        const NuScenesInstance* instance,
        t.instance.Get(a.instance_token,
                       NuScenesReferrer(t.sample_annotation, a.token, "instance_token")));
    MAMBABEV_ASSIGN_OR_RETURN(
        const NuScenesNamedRow* category,
        t.category.Get(instance->category_token,
                       NuScenesReferrer(t.instance, instance->token, "category_token")));
    if (category->name == kNuScenesBicycleRackCategory) {
      gt.bicycle_racks.push_back({a.translation, a.size_wlh, a.rotation});
      continue;
    }
    const std::string class_name = NuScenesDetectionClass(category->name);
    if (class_name.empty()) continue;
    MAMBABEV_ASSIGN_OR_RETURN(GroundTruthBox box, MakeBox(t, a, class_name, ego));
    gt.boxes.push_back(std::move(box));
  }
  return gt;
}

// One keyframe as a frame (CAN signals, command and ego future are filled per scene).
// `lidar_to_global` receives the LIDAR_TOP sensor pose, for the driving command.
absl::StatusOr<Frame> ConvertSample(const NuScenesTables& t, const std::string& dataroot,
                                    const NuScenesSample& sample, int frame_index, bool labelled,
                                    Pose* lidar_to_global, std::vector<SceneImage>* images) {
  MAMBABEV_ASSIGN_OR_RETURN(const auto keyframes, KeyframesOf(t, sample));
  MAMBABEV_ASSIGN_OR_RETURN(const Keyframe lidar,
                            RequireChannel(t, sample, keyframes, kNuScenesReferenceChannel));
  Frame f;
  f.sample_token = sample.token;
  f.timestamp_us = sample.timestamp_us;
  f.ego_pose = lidar.ego->ego_to_global;
  *lidar_to_global = Compose(f.ego_pose, lidar.calibration->sensor_to_ego);
  for (const std::string& channel : NuScenesCameraChannels()) {
    MAMBABEV_ASSIGN_OR_RETURN(const Keyframe k, RequireChannel(t, sample, keyframes, channel));
    MAMBABEV_ASSIGN_OR_RETURN(CameraFrame camera,
                              MakeCamera(t, dataroot, channel, k, f.ego_pose, frame_index, images));
    f.cameras.push_back(std::move(camera));
  }
  if (labelled) {
    MAMBABEV_ASSIGN_OR_RETURN(f.ground_truth, GroundTruthOf(t, sample, f.ego_pose));
  }
  return f;
}

// The samples of `scene`, following first_sample_token and next.
absl::StatusOr<std::vector<const NuScenesSample*>> SamplesOf(const NuScenesTables& t,
                                                             const NuScenesScene& scene) {
  std::vector<const NuScenesSample*> samples;
  std::string referrer = NuScenesReferrer(t.scene, scene.token, "first_sample_token");
  for (std::string token = scene.first_sample_token; !token.empty();) {
    if (samples.size() == t.sample.rows().size()) {
      return absl::InvalidArgumentError(
          absl::StrCat(referrer, ": the sample chain of scene \"", scene.name, "\" has a cycle"));
    }
    MAMBABEV_ASSIGN_OR_RETURN(const NuScenesSample* s, t.sample.Get(token, referrer));
    if (s->scene_token != scene.token) {
      return absl::InvalidArgumentError(absl::StrCat(
          NuScenesReferrer(t.sample, s->token, "scene_token"), ": \"", s->scene_token,
          "\", but the sample is in the chain of scene \"", scene.token, "\" (", scene.name, ")"));
    }
    samples.push_back(s);
    referrer = NuScenesReferrer(t.sample, s->token, "next");
    token = s->next;
  }
  if (samples.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(referrer, ": empty; the scene has no sample"));
  }
  return samples;
}

// Derivative of `value(k)` at frame i by the difference over its neighbouring frames (centred,
// one-sided at the ends); zero for a single frame. `times_s` are the frame times.
template <typename Value, typename Diff>
Value Differentiate(const std::vector<double>& times_s, size_t i, Value zero, const Diff& diff) {
  const size_t lo = i == 0 ? 0 : i - 1;
  const size_t hi = std::min(i + 1, times_s.size() - 1);
  if (lo == hi) return zero;
  return diff(lo, hi, times_s[hi] - times_s[lo]);
}

// CAN signals from the keyframe ego poses (docs/nuscenes.md: the CAN bus expansion is not read).
void FillCanFromPoses(std::vector<Frame>* frames) {
  const size_t n = frames->size();
  std::vector<double> times_s(n);
  for (size_t i = 0; i < n; ++i) times_s[i] = 1e-6 * (*frames)[i].timestamp_us;
  auto position = [&](size_t k) { return (*frames)[k].ego_pose.translation; };
  std::vector<Vec3> velocity_global(n);
  for (size_t i = 0; i < n; ++i) {
    velocity_global[i] =
        Differentiate(times_s, i, Vec3{0, 0, 0}, [&](size_t lo, size_t hi, double dt) {
          const Vec3 a = position(lo), b = position(hi);
          return Vec3{(b[0] - a[0]) / dt, (b[1] - a[1]) / dt, (b[2] - a[2]) / dt};
        });
  }
  for (size_t i = 0; i < n; ++i) {
    Frame& f = (*frames)[i];
    const Vec3 accel_global =
        Differentiate(times_s, i, Vec3{0, 0, 0}, [&](size_t lo, size_t hi, double dt) {
          const Vec3 &a = velocity_global[lo], &b = velocity_global[hi];
          return Vec3{(b[0] - a[0]) / dt, (b[1] - a[1]) / dt, (b[2] - a[2]) / dt};
        });
    const Quat to_ego = Conjugate(f.ego_pose.rotation);
    f.can.velocity_mps = Rotate(to_ego, velocity_global[i]);
    f.can.acceleration_mps2 = Rotate(to_ego, accel_global);
    f.can.yaw_rate_radps = Differentiate(times_s, i, 0.0, [&](size_t lo, size_t hi, double dt) {
      return AngleDiff(QuaternionYaw((*frames)[hi].ego_pose.rotation),
                       QuaternionYaw((*frames)[lo].ego_pose.rotation), 2 * M_PI) /
             dt;
    });
  }
}

// Ego futures (the next keyframes' ego positions) and VAD's driving command: the LIDAR_TOP
// position of the last of the next kFutureSteps keyframes (the frame itself at the scene's end)
// in the frame's LIDAR_TOP frame, whose x axis points to the right in nuScenes.
void FillFutureAndCommand(const std::vector<Pose>& lidar_to_global, std::vector<Frame>* frames) {
  const size_t n = frames->size();
  for (size_t i = 0; i < n; ++i) {
    Frame& f = (*frames)[i];
    FutureTrajectory future;
    for (int j = 0; j < kFutureSteps; ++j) {
      if (i + j + 1 >= n) break;
      const Vec3 p = InverseTransformPoint(f.ego_pose, (*frames)[i + j + 1].ego_pose.translation);
      future.xy[j] = {p[0], p[1]};
      future.valid[j] = true;
    }
    const size_t last = std::min(i + kFutureSteps, n - 1);
    const double right_m =
        InverseTransformPoint(lidar_to_global[i], lidar_to_global[last].translation)[0];
    f.command = right_m >= kCommandLateralM    ? DrivingCommand::kTurnRight
                : right_m <= -kCommandLateralM ? DrivingCommand::kTurnLeft
                                               : DrivingCommand::kGoStraight;
    if (f.ground_truth.has_value()) f.ground_truth->ego_future = future;
  }
}

absl::StatusOr<ConvertedScene> ConvertScene(const NuScenesTables& t, const std::string& dataroot,
                                            const NuScenesScene& scene) {
  if (scene.name.empty() || scene.name == "." || scene.name == ".." ||
      scene.name.find('/') != std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat(NuScenesReferrer(t.scene, scene.token, "name"),
                                                   ": \"", scene.name,
                                                   "\" cannot name a directory"));
  }
  MAMBABEV_ASSIGN_OR_RETURN(const auto samples, SamplesOf(t, scene));
  const bool labelled = !t.sample_annotation.rows().empty();
  ConvertedScene out;
  out.scene.name = scene.name;
  out.scene.description = scene.description;
  out.scene.cameras = NuScenesCameraChannels();
  std::vector<Pose> lidar_to_global(samples.size());
  for (size_t i = 0; i < samples.size(); ++i) {
    MAMBABEV_ASSIGN_OR_RETURN(Frame frame,
                              ConvertSample(t, dataroot, *samples[i], static_cast<int>(i), labelled,
                                            &lidar_to_global[i], &out.images));
    out.scene.frames.push_back(std::move(frame));
  }
  FillCanFromPoses(&out.scene.frames);
  FillFutureAndCommand(lidar_to_global, &out.scene.frames);
  MAMBABEV_RETURN_IF_ERROR(ValidateScene(out.scene, scene.name, {/*check_images=*/false}));
  return out;
}

absl::StatusOr<std::vector<const NuScenesScene*>> SelectScenes(
    const NuScenesTables& t, const std::vector<std::string>& names) {
  std::vector<const NuScenesScene*> selected;
  std::unordered_map<std::string, const NuScenesScene*> by_name;
  std::vector<std::string> all;
  for (const NuScenesScene& s : t.scene.rows()) {
    if (!by_name.emplace(s.name, &s).second) {
      return absl::InvalidArgumentError(absl::StrCat(NuScenesReferrer(t.scene, s.token, "name"),
                                                     ": \"", s.name, "\" names two scenes"));
    }
    all.push_back(s.name);
    if (names.empty()) selected.push_back(&s);
  }
  std::set<std::string> seen;
  for (const std::string& name : names) {
    const auto it = by_name.find(name);
    if (it == by_name.end()) {
      return absl::InvalidArgumentError(absl::StrCat(t.scene.file(), ": no scene named \"", name,
                                                     "\" (the table has ", all.size(), ": ",
                                                     absl::StrJoin(all, ", "), ")"));
    }
    if (!seen.insert(name).second) {
      return absl::InvalidArgumentError(absl::StrCat("scene \"", name, "\" is requested twice"));
    }
    selected.push_back(it->second);
  }
  return selected;
}

// Removes a directory on destruction unless released.
class DirectoryGuard {
 public:
  explicit DirectoryGuard(fs::path dir) : dir_(std::move(dir)) {}
  DirectoryGuard(const DirectoryGuard&) = delete;
  DirectoryGuard& operator=(const DirectoryGuard&) = delete;
  ~DirectoryGuard() {
    if (!dir_.empty()) {
      std::error_code ec;
      fs::remove_all(dir_, ec);
    }
  }
  void Release() { dir_.clear(); }

 private:
  fs::path dir_;
};

absl::Status PlaceImage(const SceneImage& image, const fs::path& scene_dir) {
  const fs::path target = scene_dir / image.image_path;
  std::error_code ec;
  fs::create_directories(target.parent_path(), ec);
  if (ec) {
    return absl::PermissionDeniedError(
        absl::StrCat(target.parent_path().string(), ": cannot create directory: ", ec.message()));
  }
  fs::create_hard_link(image.source, target, ec);
  if (!ec) return absl::OkStatus();
  fs::copy_file(image.source, target, fs::copy_options::overwrite_existing, ec);
  if (ec) {
    return absl::PermissionDeniedError(
        absl::StrCat(target.string(), ": cannot copy ", image.source, ": ", ec.message()));
  }
  return absl::OkStatus();
}

}  // namespace

const std::vector<std::string>& NuScenesCameraChannels() {
  static const auto* const kChannels =
      new std::vector<std::string>{"CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT",
                                   "CAM_BACK",  "CAM_BACK_LEFT",   "CAM_BACK_RIGHT"};
  return *kChannels;
}

std::string NuScenesDetectionClass(const std::string& category_name) {
  static const auto* const kMapping = new std::unordered_map<std::string, std::string>{
      {"movable_object.barrier", "barrier"},
      {"vehicle.bicycle", "bicycle"},
      {"vehicle.bus.bendy", "bus"},
      {"vehicle.bus.rigid", "bus"},
      {"vehicle.car", "car"},
      {"vehicle.construction", "construction_vehicle"},
      {"vehicle.motorcycle", "motorcycle"},
      {"human.pedestrian.adult", "pedestrian"},
      {"human.pedestrian.child", "pedestrian"},
      {"human.pedestrian.construction_worker", "pedestrian"},
      {"human.pedestrian.police_officer", "pedestrian"},
      {"movable_object.trafficcone", "traffic_cone"},
      {"vehicle.trailer", "trailer"},
      {"vehicle.truck", "truck"},
  };
  const auto it = kMapping->find(category_name);
  return it == kMapping->end() ? std::string() : it->second;
}

absl::StatusOr<Vec2> NuScenesBoxVelocity(const NuScenesTables& t, const NuScenesAnnotation& a) {
  const bool has_prev = !a.prev.empty(), has_next = !a.next.empty();
  const Vec2 unknown = {std::nan(""), std::nan("")};
  if (!has_prev && !has_next) return unknown;
  const NuScenesAnnotation* first = &a;
  const NuScenesAnnotation* last = &a;
  if (has_prev) {
    MAMBABEV_ASSIGN_OR_RETURN(
        first,
        t.sample_annotation.Get(a.prev, NuScenesReferrer(t.sample_annotation, a.token, "prev")));
  }
  if (has_next) {
    MAMBABEV_ASSIGN_OR_RETURN(
        last,
        t.sample_annotation.Get(a.next, NuScenesReferrer(t.sample_annotation, a.token, "next")));
  }
  MAMBABEV_ASSIGN_OR_RETURN(
      const NuScenesSample* first_sample,
      t.sample.Get(first->sample_token,
                   NuScenesReferrer(t.sample_annotation, first->token, "sample_token")));
  MAMBABEV_ASSIGN_OR_RETURN(
      const NuScenesSample* last_sample,
      t.sample.Get(last->sample_token,
                   NuScenesReferrer(t.sample_annotation, last->token, "sample_token")));
  const double dt_s = 1e-6 * (last_sample->timestamp_us - first_sample->timestamp_us);
  if (!(dt_s > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat(NuScenesReferrer(t.sample_annotation, a.token, has_next ? "next" : "prev"),
                     ": the samples of annotations \"", first->token, "\" and \"", last->token,
                     "\" are not in time order"));
  }
  const double max_dt_s = (has_prev && has_next ? 2.0 : 1.0) * kNuScenesMaxVelocityTimeDiffS;
  if (dt_s > max_dt_s) return unknown;
  return Vec2{(last->translation[0] - first->translation[0]) / dt_s,
              (last->translation[1] - first->translation[1]) / dt_s};
}

absl::StatusOr<std::vector<ConvertedScene>> ConvertNuScenes(
    const NuScenesTables& tables, const std::string& dataroot,
    const std::vector<std::string>& scene_names) {
  MAMBABEV_ASSIGN_OR_RETURN(const auto selected, SelectScenes(tables, scene_names));
  std::vector<ConvertedScene> out;
  for (const NuScenesScene* scene : selected) {
    MAMBABEV_ASSIGN_OR_RETURN(ConvertedScene converted, ConvertScene(tables, dataroot, *scene));
    out.push_back(std::move(converted));
  }
  return out;
}

absl::Status WriteConvertedScene(const ConvertedScene& converted, const std::string& out_dir) {
  const fs::path target = fs::path(out_dir) / converted.scene.name;
  const fs::path partial = fs::path(out_dir) / ("." + converted.scene.name + ".partial");
  std::error_code ec;
  if (fs::exists(target, ec) && !fs::is_regular_file(target / kSceneManifestName, ec)) {
    return absl::FailedPreconditionError(absl::StrCat(target.string(),
                                                      ": exists and is not a scene directory (no ",
                                                      kSceneManifestName, "); not replaced"));
  }
  fs::remove_all(partial, ec);
  DirectoryGuard guard(partial);
  for (const SceneImage& image : converted.images) {
    MAMBABEV_RETURN_IF_ERROR(PlaceImage(image, partial));
  }
  MAMBABEV_RETURN_IF_ERROR(WriteScene(converted.scene, partial.string()));
  fs::remove_all(target, ec);
  if (ec) {
    return absl::PermissionDeniedError(
        absl::StrCat(target.string(), ": cannot replace: ", ec.message()));
  }
  fs::rename(partial, target, ec);
  if (ec) {
    return absl::InternalError(absl::StrCat(target.string(), ": rename failed: ", ec.message()));
  }
  guard.Release();
  return absl::OkStatus();
}

}  // namespace mambabev
