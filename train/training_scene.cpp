#include "train/training_scene.h"

#include "base/status_macros.h"
#include "scene/scene.h"
#include "scene/scene_io.h"

namespace mambabev {
namespace {

static_assert(kSceneFutureSteps == kFutureSteps && kSceneFutureStepS == kFutureStepS,
              "training_scene.h's future layout must be the scene format's");
static_assert(static_cast<int>(DrivingCommand::kTurnRight) == 0 &&
                  static_cast<int>(DrivingCommand::kTurnLeft) == 1 &&
                  static_cast<int>(DrivingCommand::kGoStraight) == 2,
              "scene commands must index the planning head's trajectories");

std::optional<TrainingFuture> FutureOf(const std::optional<FutureTrajectory>& f) {
  if (!f.has_value()) return std::nullopt;
  TrainingFuture future;
  for (size_t t = 0; t < future.xy.size(); ++t) future.xy[t] = f->xy[t];
  future.num_valid = f->NumValid();
  return future;
}

TrainingBox BoxOf(const GroundTruthBox& b) {
  TrainingBox box;
  box.class_name = b.class_name;
  box.center_ego = b.center_ego;
  box.size_wlh = b.size_wlh;
  box.yaw_ego = b.yaw_ego;
  box.velocity_ego = b.velocity_ego;
  box.num_points = b.NumPoints();
  box.future = FutureOf(b.future);
  return box;
}

TrainingFrame FrameOf(const Frame& f, const std::string& dir) {
  TrainingFrame frame;
  frame.timestamp_us = f.timestamp_us;
  frame.ego_pose = f.ego_pose;
  for (const CameraFrame& c : f.cameras) {
    frame.cameras.push_back(TrainingCamera{c.name, dir + "/" + c.image_path, c.width, c.height,
                                           c.intrinsics, c.camera_to_ego});
  }
  frame.can.velocity_mps = f.can.velocity_mps;
  frame.can.acceleration_mps2 = f.can.acceleration_mps2;
  frame.can.rotation_rate_radps = {0.0, 0.0, f.can.yaw_rate_radps};
  frame.command = static_cast<int>(f.command);
  if (f.ground_truth.has_value()) {
    frame.boxes.emplace();
    for (const GroundTruthBox& b : f.ground_truth->boxes) frame.boxes->push_back(BoxOf(b));
    frame.ego_future = FutureOf(f.ground_truth->ego_future);
  }
  return frame;
}

}  // namespace

absl::StatusOr<std::vector<TrainingScene>> ReadTrainingScenes(const std::vector<std::string>& paths) {
  MAMBABEV_ASSIGN_OR_RETURN(const std::vector<std::string> dirs, FindSceneDirs(paths));
  std::vector<TrainingScene> scenes;
  for (const std::string& dir : dirs) {
    MAMBABEV_ASSIGN_OR_RETURN(const Scene scene, ReadScene(dir));
    TrainingScene s;
    s.dir = dir;
    for (const Frame& f : scene.frames) s.frames.push_back(FrameOf(f, dir));
    scenes.push_back(std::move(s));
  }
  return scenes;
}

}  // namespace mambabev
