// Scene: the in-memory form of a scene directory (docs/scene_format.md): a manifest scene.json
// plus image files, one frame per keyframe (2 Hz in nuScenes).
//
// Frames and units: the ego frame is x forward, y left, z up; poses map a child frame into its
// parent (ego -> global, camera -> ego), quaternions are [w, x, y, z]; metres, seconds (timestamps
// in microseconds), radians. Plain value types; ReadScene / WriteScene (scene_io.h) convert them.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "scene/geometry.h"

namespace mambabev {

inline constexpr int kSceneFormatVersion = 1;
// Future horizon of motion and planning ground truth: 6 steps of 0.5 s (3 s).
inline constexpr int kFutureSteps = 6;
inline constexpr double kFutureStepS = 0.5;

// The 10 nuScenes detection classes, in the devkit's order (detection_cvpr_2019 class_range).
inline constexpr int kNumDetectionClasses = 10;
const std::array<std::string, kNumDetectionClasses>& DetectionClassNames();
// Index into DetectionClassNames(), or -1 for an unknown name.
int DetectionClassIndex(const std::string& name);
// The devkit's 8 attribute names; "" (no attribute) is also accepted where attributes appear.
const std::vector<std::string>& AttributeNames();
bool IsKnownAttribute(const std::string& name);  // true for "" and the 8 names

// VAD's driving command (input of the planner, chosen by the ground-truth route).
enum class DrivingCommand : int { kTurnRight = 0, kTurnLeft = 1, kGoStraight = 2 };

struct CameraFrame {
  std::string name;        // must equal Scene::cameras[j] for the j-th camera of every frame
  std::string image_path;  // relative to the scene directory, e.g. "images/000003/CAM_FRONT.jpg"
  int width = 0;           // pixels
  int height = 0;
  std::array<double, 9> intrinsics{};  // row-major 3x3 K (pixels), last row 0 0 1
  Pose camera_to_ego;                  // camera optical frame (x right, y down, z forward) -> ego
};

struct CanBusSample {
  Vec3 velocity_mps{0.0, 0.0, 0.0};       // ego frame
  Vec3 acceleration_mps2{0.0, 0.0, 0.0};  // ego frame
  double yaw_rate_radps = 0.0;            // about +z, counter-clockwise positive
};

// A future trajectory sampled at kFutureStepS: positions in the CURRENT frame's ego frame.
// valid is a prefix mask (valid steps first); positions of invalid steps are ignored.
struct FutureTrajectory {
  std::array<Vec2, kFutureSteps> xy{};
  std::array<bool, kFutureSteps> valid{};
  std::optional<std::array<double, kFutureSteps>> yaw_ego;  // agents only; heading per step
  int NumValid() const;
};

struct GroundTruthBox {
  std::string class_name;   // one of DetectionClassNames()
  std::string instance_id;  // stable across the frames of a scene ("" if unknown)
  Vec3 center_global{};     // box centre, global frame (m)
  Vec3 center_ego{};        // same centre in this frame's ego frame
  Vec3 size_wlh{};          // width, length, height (m), all > 0
  Quat rotation_global{1.0, 0.0, 0.0, 0.0};
  double yaw_ego = 0.0;        // heading in the ego frame (rad)
  Vec2 velocity_global{};      // m/s, NaN (null in JSON) where the devkit has none
  Vec2 velocity_ego{};         // same velocity rotated into the ego frame
  std::string attribute_name;  // one of AttributeNames() or ""
  int num_lidar_pts = -1;      // -1: unknown (the devkit's zero-points filter then keeps the box)
  int num_radar_pts = -1;
  std::optional<FutureTrajectory> future;  // motion ground truth

  // lidar + radar points as the devkit's num_pts: -1 when both are unknown.
  int NumPoints() const;
};

// A static_object.bicycle_rack annotation (global frame), for the devkit's rack filter.
struct RackBox {
  Vec3 center_global{};
  Vec3 size_wlh{};
  Quat rotation_global{1.0, 0.0, 0.0, 0.0};
};

struct GroundTruth {
  std::vector<GroundTruthBox> boxes;
  std::optional<FutureTrajectory> ego_future;  // planning ground truth (no yaw)
  std::vector<RackBox> bicycle_racks;
};

struct Frame {
  std::string sample_token;  // unique within the scene (and across the scenes of an evaluation)
  int64_t timestamp_us = 0;  // strictly increasing along the scene
  Pose ego_pose;             // ego -> global at the keyframe (nuScenes: the LIDAR_TOP pose)
  std::vector<CameraFrame> cameras;
  CanBusSample can;
  DrivingCommand command = DrivingCommand::kGoStraight;
  std::optional<GroundTruth> ground_truth;
};

struct Scene {
  std::string name;
  std::string description;
  std::vector<std::string> cameras;  // camera names, in the order every frame lists them
  std::vector<Frame> frames;
};

}  // namespace mambabev
