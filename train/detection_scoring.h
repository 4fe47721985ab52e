// Scores a network's detections on held-out scenes with the project's nuScenes detection metrics
// (tools/eval/detection_eval.h), exactly as `mambabev-eval detection` scores the submission a
// client writes from the server's results: each ego-frame box goes to the global frame through
// its frame's ego pose, gets the class's default attribute from its speed (DefaultAttributeName,
// as the server assigns it), and the ground truth is the scenes' own (DetectionGroundTruth).
//
// This header names no scene-format type: model/core/config.h and scene/scene.h both
// declare mambabev::DrivingCommand, and the callers (the trainer) include the model's.
//
// Threading: immutable after Open; Score may run on several threads at once.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace mambabev {

// One detection in its frame's ego frame (x forward, y left, z up; metres, radians, m/s).
struct EgoDetection {
  std::string class_name;  // a nuScenes detection class name
  std::array<double, 3> center{};
  std::array<double, 3> size_wlh{};  // > 0
  double yaw = 0.0;
  std::array<double, 2> velocity{};
  double score = 0.0;
};

struct DetectionScore {
  double mean_ap = 0.0;
  double nd_score = 0.0;
  // trans, scale, orient, vel, attr (the devkit's order); 1 for a class without a match.
  std::array<double, 5> tp_errors{};
  int64_t frames = 0;
  int64_t gt_boxes = 0;  // after the devkit's filters (range, points, bicycle racks)
};

class DetectionScorer {
 public:
  // Reads the scenes (FindSceneDirs over `paths`, images not checked). InvalidArgument when a
  // frame has no ground truth or a sample token repeats; the reader's errors otherwise.
  static absl::StatusOr<std::unique_ptr<DetectionScorer>> Open(const std::vector<std::string>& paths);

  // Frames of each scene, in FindSceneDirs order.
  const std::vector<size_t>& frames_per_scene() const { return frames_per_scene_; }

  // detections[scene][frame]: that frame's boxes. InvalidArgument when the shape differs from
  // frames_per_scene() or a class name is unknown.
  absl::StatusOr<DetectionScore> Score(
      const std::vector<std::vector<std::vector<EgoDetection>>>& detections) const;

  ~DetectionScorer();

 private:
  struct Frames;
  DetectionScorer(std::unique_ptr<Frames> frames, std::vector<size_t> frames_per_scene);

  std::unique_ptr<Frames> frames_;  // ground truth and ego poses, scene by scene
  std::vector<size_t> frames_per_scene_;
};

}  // namespace mambabev
