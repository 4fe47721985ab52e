// The parts of scene directories (docs/scene_format.md) that training reads, as plain values
// that do not depend on the scene format's headers: model/core/config.h and scene/scene.h
// both declare mambabev::DrivingCommand, so no translation unit can include both, and the
// trainer needs the model's. ReadTrainingScenes is the only place that sees scene.
//
// Frames and units as the scene format: ego frame x forward, y left, z up; metres, radians,
// seconds (timestamps in microseconds); poses child -> parent.
//
// Threading: pure functions (ReadTrainingScenes reads files).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "model/core/ego_motion.h"

namespace mambabev {

// Future trajectories of the scene format: kSceneFutureSteps positions kSceneFutureStepS apart
// (training_scene.cpp checks these against scene/scene.h).
inline constexpr int kSceneFutureSteps = 6;
inline constexpr double kSceneFutureStepS = 0.5;

// Positions at kSceneFutureStepS, 2 * kSceneFutureStepS, ... after the frame, in that frame's ego
// frame (m). The first num_valid steps are valid (the scene format's valid masks are prefixes);
// the positions of the others are meaningless.
struct TrainingFuture {
  std::array<std::array<double, 2>, kSceneFutureSteps> xy{};
  int num_valid = 0;
};

// One annotated box, ego-frame fields only.
struct TrainingBox {
  std::string class_name;
  std::array<double, 3> center_ego{};  // geometric centre (m)
  std::array<double, 3> size_wlh{};    // width, length, height (m)
  double yaw_ego = 0.0;                // heading of the length axis from ego x (rad)
  std::array<double, 2> velocity_ego{};  // m/s; NaN where unknown
  int num_points = -1;                 // lidar + radar points; -1 unknown
  std::optional<TrainingFuture> future;  // the box centre's future positions (motion ground truth)
};

struct TrainingCamera {
  std::string name;
  std::string image_file;  // path of the image file (scene directory joined)
  int width = 0;           // pixels
  int height = 0;
  std::array<double, 9> intrinsics{};  // row-major K
  Pose camera_to_ego;
};

struct TrainingFrame {
  int64_t timestamp_us = 0;
  Pose ego_pose;  // ego -> global
  std::vector<TrainingCamera> cameras;
  CanSignals can;  // velocity, acceleration, yaw rate as rotation_rate z (as the streaming client sends it)
  // VAD's driving command as an index into the planning head's trajectories (kDrivingCommands
  // order: 0 turn right, 1 turn left, 2 go straight; the scene format's values).
  int command = 2;
  std::optional<std::vector<TrainingBox>> boxes;  // absent: the frame has no ground truth
  std::optional<TrainingFuture> ego_future;       // planning ground truth; only with boxes
};

struct TrainingScene {
  std::string dir;
  std::vector<TrainingFrame> frames;
};

// FindSceneDirs over `paths`, then ReadScene of each with its images checked: NotFound naming
// the file for a missing image, InvalidArgument for a malformed manifest (the reader's message).
absl::StatusOr<std::vector<TrainingScene>> ReadTrainingScenes(const std::vector<std::string>& paths);

}  // namespace mambabev
