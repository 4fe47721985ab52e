#include "train/detection_scoring.h"

#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "base/attributes.h"
#include "base/status_macros.h"
#include "scene/box_util.h"
#include "scene/geometry.h"
#include "scene/scene_io.h"
#include "tools/eval/detection_eval.h"
#include "tools/eval/detection_input.h"

namespace mambabev {

struct DetectionScorer::Frames {
  std::vector<DetectionSample> samples;  // ground truth, scene by scene, frames in order
  std::vector<Pose> ego_poses;           // same order
};

namespace {

// The box a client's submission holds for `d` (client/scene/submission.cpp: centre and velocity
// rotated by the ego pose, rotation = pose rotation * yaw, the default attribute from the
// global speed).
DetectionBox GlobalBox(const EgoDetection& d, int class_index, const Pose& ego_pose) {
  DetectionBox box;
  box.class_index = class_index;
  box.translation = TransformPoint(ego_pose, d.center);
  box.size_wlh = d.size_wlh;
  box.rotation = Multiply(Normalized(ego_pose.rotation), YawToQuaternion(d.yaw));
  const Vec3 v = Rotate(ego_pose.rotation, {d.velocity[0], d.velocity[1], 0.0});
  box.velocity = {v[0], v[1]};
  box.attribute_name = DefaultAttributeName(d.class_name, std::hypot(v[0], v[1]));
  box.score = d.score;
  return box;
}

}  // namespace

DetectionScorer::DetectionScorer(std::unique_ptr<Frames> frames,
                                 std::vector<size_t> frames_per_scene)
    : frames_(std::move(frames)), frames_per_scene_(std::move(frames_per_scene)) {}

DetectionScorer::~DetectionScorer() = default;

absl::StatusOr<std::unique_ptr<DetectionScorer>> DetectionScorer::Open(
    const std::vector<std::string>& paths) {
  MAMBABEV_ASSIGN_OR_RETURN(const std::vector<std::string> dirs, FindSceneDirs(paths));
  std::vector<Scene> scenes;
  auto frames = std::make_unique<Frames>();
  std::vector<size_t> frames_per_scene;
  for (const std::string& dir : dirs) {
    MAMBABEV_ASSIGN_OR_RETURN(Scene scene, ReadScene(dir, {/*check_images=*/false}));
    frames_per_scene.push_back(scene.frames.size());
    for (const Frame& f : scene.frames) frames->ego_poses.push_back(f.ego_pose);
    scenes.push_back(std::move(scene));
  }
  MAMBABEV_ASSIGN_OR_RETURN(frames->samples, DetectionGroundTruth(scenes));
  return std::unique_ptr<DetectionScorer>(
      new DetectionScorer(std::move(frames), std::move(frames_per_scene)));
}

absl::StatusOr<DetectionScore> DetectionScorer::Score(
    const std::vector<std::vector<std::vector<EgoDetection>>>& detections) const {
  if (detections.size() != frames_per_scene_.size()) {
    return absl::InvalidArgumentError(absl::StrCat("detections for ", detections.size(),
                                                   " scenes; expected ", frames_per_scene_.size()));
  }
  std::vector<DetectionSample> samples = frames_->samples;
  size_t next = 0;
  for (size_t s = 0; s < detections.size(); ++s) {
    if (detections[s].size() != frames_per_scene_[s]) {
      return absl::InvalidArgumentError(absl::StrCat("scene ", s, ": detections for ",
                                                     detections[s].size(), " frames; expected ",
                                                     frames_per_scene_[s]));
    }
    for (const std::vector<EgoDetection>& frame : detections[s]) {
      for (const EgoDetection& d : frame) {
        const int class_index = DetectionClassIndex(d.class_name);
        if (class_index < 0)
          return absl::InvalidArgumentError(absl::StrCat("unknown class \"", d.class_name, "\""));
        samples[next].pred.push_back(GlobalBox(d, class_index, frames_->ego_poses[next]));
      }
      ++next;
    }
  }
  const DetectionMetrics metrics = EvaluateDetection(std::move(samples));
  DetectionScore score;
  score.mean_ap = metrics.mean_ap;
  score.nd_score = metrics.nd_score;
  score.tp_errors = metrics.tp_errors;
  score.frames = static_cast<int64_t>(next);
  score.gt_boxes = metrics.gt_counts.after_bike_rack;
  return score;
}

}  // namespace mambabev
