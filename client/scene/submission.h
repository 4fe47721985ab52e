// The nuScenes detection submission file (docs/evaluation.md, read by mambabev-eval) built from
// FrameResults:
//   {"meta": {"use_camera": true, "use_lidar": false, "use_radar": false, "use_map": false,
//             "use_external": false},
//    "results": {sample_token: [{sample_token, translation, size, rotation, velocity,
//                                detection_name, detection_score, attribute_name}, ...]}}
// Boxes are in the GLOBAL frame, derived from each detection's ego box and the frame's ego pose
// (ego -> global, R and t) as the devkit's tooling does for predictions: translation R c + t,
// rotation q_ego * q_yaw (quaternion [w, x, y, z]), velocity the xy of R [vx, vy, 0]; size
// [w, l, h]. attribute_name is DefaultAttributeName (base/attributes.h) of the class and
// the global speed.
//
// Threading: SubmissionBuilder is thread-compatible.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "mambabev/v1/mambabev.pb.h"
#include "scene/geometry.h"

namespace mambabev::client {

// One detection as a submission box of sample `sample_token`.
nlohmann::ordered_json SubmissionBox(const v1::Detection& detection, const Pose& ego_pose,
                             const std::string& sample_token);

class SubmissionBuilder {
 public:
  // The detections of one sample (an empty list for a frame without a result: the evaluator
  // needs every sample of the scene). A sample added twice keeps its last boxes.
  void Add(const std::string& sample_token, const Pose& ego_pose, const v1::FrameResult& result);
  void AddEmpty(const std::string& sample_token);

  // The whole document, samples in the order they were first added.
  nlohmann::ordered_json ToJson() const;
  // Writes ToJson() to `path`; false when the file cannot be written.
  bool Write(const std::string& path) const;

  size_t num_samples() const { return samples_.size(); }

 private:
  std::vector<std::pair<std::string, nlohmann::ordered_json>> samples_;
};

}  // namespace mambabev::client
