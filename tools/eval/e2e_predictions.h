// Predictions for the motion and planning evaluation (format "mambabev.e2e_predictions",
// docs/evaluation.md). Everything is in the sample's ego frame (x forward, y left, metres):
//   {"format": "mambabev.e2e_predictions", "format_version": 1,
//    "results": {sample_token: {
//      "agents": [{"class_name", "score", "center_ego" [x,y,z], "size_wlh", "yaw_ego",
//                  "modes": [[[x,y] x 6] x M], "mode_scores": [M]}],
//      "ego_plan": [[x,y] x 6]}}}
// Mode positions are absolute positions (not offsets) at 0.5 s .. 3 s. Errors name the file,
// sample and field (InvalidArgument). Thread-compatible.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "scene/json_cursor.h"
#include "scene/scene.h"

namespace mambabev {

using Trajectory = std::array<Vec2, kFutureSteps>;

struct PredictedAgent {
  int class_index = 0;  // into DetectionClassNames()
  double score = 0.0;   // detection confidence
  Vec3 center_ego{};
  Vec3 size_wlh{};
  double yaw_ego = 0.0;
  std::vector<Trajectory> modes;    // at least one
  std::vector<double> mode_scores;  // one per mode (reported, not used by the metrics)
};

struct E2eSamplePrediction {
  std::vector<PredictedAgent> agents;
  std::optional<Trajectory> ego_plan;
};

struct E2ePredictions {
  std::vector<std::pair<std::string, E2eSamplePrediction>> results;  // file order
};

// Which parts each sample must carry (motion: agents; planning: ego_plan).
struct E2eRequirements {
  bool agents = false;
  bool ego_plan = false;
};

absl::StatusOr<E2ePredictions> ParseE2ePredictions(const Json& doc, const std::string& file,
                                                   const E2eRequirements& required);

// For each scene frame (in scene order), its prediction. Error naming the token when a frame has
// none or the file has a sample that is not in the scenes.
absl::StatusOr<std::vector<E2eSamplePrediction>> PredictionsForFrames(
    const std::vector<Scene>& scenes, E2ePredictions predictions, const std::string& file);

}  // namespace mambabev
