// Inputs of the detection evaluation: ground truth from scenes and predictions in the nuScenes
// submission format (docs/evaluation.md):
//   {"meta": {...}, "results": {sample_token: [{sample_token, translation, size, rotation,
//    velocity, detection_name, detection_score, attribute_name}, ...]}}
//
// Stricter than the devkit where the devkit would compute a silently wrong number: every error
// names the file, the sample token and the field, e.g.
//   pred.json: results["ab12"][3].rotation: not a unit quaternion (norm 0.5)
// All errors are InvalidArgument (NotFound for unreadable files). Thread-compatible.
#pragma once

#include <istream>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "scene/json_cursor.h"
#include "scene/scene.h"
#include "tools/eval/detection_eval.h"

namespace mambabev {

// Predicted boxes per sample, in the order of the file's "results" object.
struct Submission {
  Json meta;
  std::vector<std::pair<std::string, std::vector<DetectionBox>>> results;
};

// Reads a submission file, streaming: each box is checked and converted as soon as the parser
// has it, so memory stays proportional to the boxes kept, not to the JSON document. Checks every
// box: sample_token equals its key; translation, size, rotation, velocity finite with the right
// lengths; size > 0; unit rotation (within kUnitQuaternionTolerance); known detection_name and
// attribute_name; finite detection_score; at most max_boxes_per_sample boxes per sample; no
// sample key twice. NotFound if the file cannot be opened.
absl::StatusOr<Submission> ReadSubmission(const std::string& path, int max_boxes_per_sample);
// The same over JSON text; `file` prefixes errors.
absl::StatusOr<Submission> ParseSubmission(const std::string& json_text, const std::string& file,
                                           int max_boxes_per_sample);

// Ground truth of every frame of the scenes (frames without ground_truth are an error), with
// the frame's ego translation and bicycle racks. Sample tokens must be unique across scenes.
absl::StatusOr<std::vector<DetectionSample>> DetectionGroundTruth(const std::vector<Scene>& scenes);

// Joins ground truth and predictions, ordered as the submission (the devkit's tie-breaking order).
// Error if a sample of the scenes has no entry in the submission or the submission has a sample
// that is not in the scenes (the devkit asserts equal sets).
absl::StatusOr<std::vector<DetectionSample>> JoinDetections(std::vector<DetectionSample> gt,
                                                            Submission submission,
                                                            const std::string& pred_file);

}  // namespace mambabev
