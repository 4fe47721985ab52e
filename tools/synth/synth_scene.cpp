#include "tools/synth/synth_scene.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "base/attributes.h"
#include "base/rng.h"
#include "base/status_macros.h"
#include "scene/box_util.h"
#include "scene/scene_io.h"
#include "tools/synth/lidar_counts.h"
#include "tools/synth/renderer.h"
#include "tools/synth/rig.h"
#include "tools/synth/rigid.h"

namespace mambabev {

namespace {

constexpr int kJpegQuality = 90;

double YawOfPose(const Pose& p) { return QuaternionYaw(p.rotation); }

Vec2 ToEgoXy(const Pose& ego, const Vec3& global) {
  const Vec3 p = InverseTransformPoint(ego, global);
  return {p[0], p[1]};
}

// VAD's rule on the ego's lateral displacement at the last future step (its frame: x right):
// >= 2 m to the right turns right, >= 2 m to the left turns left. Our ego frame has y left.
DrivingCommand CommandFromFuture(const FutureTrajectory& future) {
  const double right_m = -future.xy[kFutureSteps - 1][1];
  if (right_m >= 2.0) return DrivingCommand::kTurnRight;
  if (right_m <= -2.0) return DrivingCommand::kTurnLeft;
  return DrivingCommand::kGoStraight;
}

FutureTrajectory EgoFuture(const SynthWorld& world, double t_s, const Pose& ego) {
  FutureTrajectory f;
  for (int j = 0; j < kFutureSteps; ++j) {
    f.xy[j] = ToEgoXy(ego, world.EgoPose(t_s + (j + 1) * kFutureStepS).translation);
    f.valid[j] = true;
  }
  return f;
}

GroundTruthBox MakeBox(const SynthWorld& world, size_t i, double t_s, double dt_s,
                       const Pose& ego) {
  const SynthObject& o = world.objects()[i];
  const ObjectState now = world.ObjectAt(i, t_s);
  const ObjectState prev = world.ObjectAt(i, t_s - dt_s), next = world.ObjectAt(i, t_s + dt_s);
  // The devkit's centred difference over the neighbouring keyframes (the tracks continue
  // beyond the scene, so the first and last frames are centred too).
  const Vec3 v_global = {(next.center_global[0] - prev.center_global[0]) / (2.0 * dt_s),
                         (next.center_global[1] - prev.center_global[1]) / (2.0 * dt_s), 0.0};
  const Vec3 v_ego = Rotate(Conjugate(ego.rotation), v_global);
  const double ego_yaw = YawOfPose(ego);
  GroundTruthBox b = BoxFromEgo(ego, InverseTransformPoint(ego, now.center_global), o.size_wlh,
                                WrapAngle(now.yaw_global - ego_yaw), {v_ego[0], v_ego[1]});
  b.class_name = DetectionClassNames()[o.class_index];
  b.instance_id = o.instance_id;
  b.attribute_name = DefaultAttributeName(b.class_name, std::hypot(v_global[0], v_global[1]));
  FutureTrajectory f;
  f.yaw_ego.emplace();
  for (int j = 0; j < kFutureSteps; ++j) {
    const ObjectState s = world.ObjectAt(i, t_s + (j + 1) * kFutureStepS);
    f.xy[j] = ToEgoXy(ego, s.center_global);
    f.valid[j] = true;
    (*f.yaw_ego)[j] = WrapAngle(s.yaw_global - ego_yaw);
  }
  b.future = f;
  return b;
}

CameraFrame MakeCameraFrame(const RigCamera& cam, int frame_index) {
  CameraFrame c;
  c.name = cam.name;
  c.image_path = absl::StrFormat("images/%06d/%s.jpg", frame_index, cam.name);
  c.width = cam.width;
  c.height = cam.height;
  c.intrinsics = {cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0};
  c.camera_to_ego.translation = cam.translation;
  c.camera_to_ego.rotation = cam.rotation;
  return c;
}

absl::Status WriteJpeg(const RenderTarget& image, const std::string& path) {
  std::vector<uint8_t> bytes;
  try {
    bytes = EncodeJpeg(image);
  } catch (const cv::Exception& e) {
    return absl::InternalError(absl::StrCat(path, ": cannot encode image: ", e.what()));
  }
  std::ofstream out(path, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  out.close();
  if (!out) return absl::PermissionDeniedError(absl::StrCat(path, ": cannot write image"));
  return absl::OkStatus();
}

absl::Status RangeError(const char* field, const std::string& value, const std::string& range) {
  return absl::InvalidArgumentError(
      absl::StrCat(field, ": ", value, " is out of range (expected ", range, ")"));
}

}  // namespace

absl::Status ValidateSynthOptions(const SynthOptions& o) {
  if (o.frames < 1 || o.frames > kMaxSynthFrames) {
    return RangeError("frames", absl::StrCat(o.frames), absl::StrCat("1..", kMaxSynthFrames));
  }
  if (!(o.hz > 0.0 && o.hz <= 20.0)) return RangeError("hz", absl::StrCat(o.hz), "(0, 20]");
  if (o.width < 16 || o.width > 4096) return RangeError("width", absl::StrCat(o.width), "16..4096");
  if (o.height < 16 || o.height > 4096) {
    return RangeError("height", absl::StrCat(o.height), "16..4096");
  }
  if (o.objects < 0 || o.objects > 500) {
    return RangeError("objects", absl::StrCat(o.objects), "0..500");
  }
  if (o.scene_index < 0) return RangeError("scene_index", absl::StrCat(o.scene_index), ">= 0");
  return absl::OkStatus();
}

std::string SyntheticSceneName(const SynthOptions& options) {
  return absl::StrFormat("synth-%d-%03d", options.seed, options.scene_index);
}

void RenderFrame(const SynthWorld& world, const SynthOptions& options, int frame_index,
                 RenderedFrame* out) {
  const double t = frame_index / options.hz, dt = 1.0 / options.hz;
  const uint64_t scene_seed = DeriveSeed(options.seed, options.scene_index);
  out->frame = Frame();
  Frame& f = out->frame;
  f.sample_token = HexToken(scene_seed, DeriveSeed(0x5a3ULL, frame_index));
  f.timestamp_us =
      kSynthEpochUs + options.scene_index * int64_t{1000000000} + std::llround(t * 1e6);
  f.ego_pose = world.EgoPose(t);
  const std::vector<RigCamera> rig = SyntheticRig(options.width, options.height);
  for (const RigCamera& cam : rig) f.cameras.push_back(MakeCameraFrame(cam, frame_index));

  const double ego_s = world.EgoS(t);
  const double speed = world.ego_speed().Speed(t);
  const double curvature = world.road().At(ego_s).curvature_per_m;
  f.can.velocity_mps = {speed, 0.0, 0.0};
  f.can.acceleration_mps2 = {world.ego_speed().Acceleration(t), curvature * speed * speed, 0.0};
  f.can.yaw_rate_radps = curvature * speed;

  GroundTruth gt;
  gt.ego_future = EgoFuture(world, t, f.ego_pose);
  f.command = CommandFromFuture(*gt.ego_future);
  FrameView view;
  view.ego_to_global = Rigid::FromPose(f.ego_pose);
  view.road = &world.road();
  view.ego_s_m = ego_s;
  std::vector<EgoBox> lidar_boxes;
  std::vector<int> classes;
  for (size_t i = 0; i < world.objects().size(); ++i) {
    const ObjectState s = world.ObjectAt(i, t);
    const Vec3 c = InverseTransformPoint(f.ego_pose, s.center_global);
    if (std::fabs(c[0]) > kAnnotatedHalfRangeM || std::fabs(c[1]) > kAnnotatedHalfRangeM) {
      continue;
    }
    gt.boxes.push_back(MakeBox(world, i, t, dt, f.ego_pose));
    const GroundTruthBox& b = gt.boxes.back();
    lidar_boxes.push_back({b.center_ego, b.size_wlh, b.yaw_ego});
    classes.push_back(world.objects()[i].class_index);
    view.objects.push_back(
        {&world.mesh(i), b.center_ego, b.yaw_ego, world.mesh_radius_m(i), static_cast<int32_t>(i)});
  }
  const std::vector<int> hits = CountLidarHits(lidar_boxes);
  for (size_t j = 0; j < gt.boxes.size(); ++j) {
    gt.boxes[j].num_lidar_pts = hits[j];
    gt.boxes[j].num_radar_pts = RadarPointsProxy(classes[j], hits[j]);
  }
  f.ground_truth = std::move(gt);
  out->images.resize(rig.size());
  for (size_t j = 0; j < rig.size(); ++j) RenderCamera(rig[j], view, &out->images[j]);
}

absl::Status WriteSyntheticScene(const SynthWorld& world, const SynthOptions& options,
                                 const std::string& dir) {
  MAMBABEV_RETURN_IF_ERROR(ValidateSynthOptions(options));
  Scene scene;
  scene.name = SyntheticSceneName(options);
  scene.description = absl::StrFormat(
      "synthetic scene (mambabev-scene synth): seed %d, scene %d, %d frames at %g Hz, %dx%d "
      "images, about %d objects in range",
      options.seed, options.scene_index, options.frames, options.hz, options.width, options.height,
      options.objects);
  for (const RigCamera& cam : SyntheticRig(options.width, options.height)) {
    scene.cameras.push_back(cam.name);
  }
  RenderedFrame rf;
  for (int k = 0; k < options.frames; ++k) {
    RenderFrame(world, options, k, &rf);
    for (size_t j = 0; j < rf.images.size(); ++j) {
      const std::filesystem::path path =
          std::filesystem::path(dir) / rf.frame.cameras[j].image_path;
      std::error_code ec;
      std::filesystem::create_directories(path.parent_path(), ec);
      if (ec) {
        return absl::PermissionDeniedError(
            absl::StrCat(path.parent_path().string(), ": cannot create directory: ", ec.message()));
      }
      MAMBABEV_RETURN_IF_ERROR(WriteJpeg(rf.images[j], path.string()));
    }
    scene.frames.push_back(std::move(rf.frame));
  }
  return WriteScene(scene, dir);
}

std::vector<uint8_t> EncodeJpeg(const RenderTarget& image) {
  cv::Mat bgr(image.height, image.width, CV_8UC3);
  for (int v = 0; v < image.height; ++v) {
    uint8_t* row = bgr.ptr<uint8_t>(v);
    for (int u = 0; u < image.width; ++u) {
      const Rgb& c = image.color[v * image.width + u];
      row[3 * u] = c.b;
      row[3 * u + 1] = c.g;
      row[3 * u + 2] = c.r;
    }
  }
  std::vector<uint8_t> bytes;
  cv::imencode(".jpg", bgr, bytes, {cv::IMWRITE_JPEG_QUALITY, kJpegQuality});
  return bytes;
}

}  // namespace mambabev
