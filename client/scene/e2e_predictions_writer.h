// The motion and planning prediction file (format "mambabev.e2e_predictions", read by
// mambabev-eval's motion and planning metrics; tools/eval/e2e_predictions.h) built from
// FrameResults that carry forecasts and / or a plan. Everything stays in each sample's ego frame:
//   agents: every detection with forecasts (class_name, score, center_ego, size_wlh, yaw_ego,
//           modes as absolute positions, mode_scores);
//   ego_plan: the plan's positions, when the result has one.
// A sample without an OK result gets no agents and no plan.
//
// Threading: thread-compatible.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "mambabev/v1/mambabev.pb.h"

namespace mambabev::client {

class E2ePredictionsBuilder {
 public:
  void Add(const std::string& sample_token, const v1::FrameResult& result);

  // The whole document, samples in the order they were added.
  nlohmann::ordered_json ToJson() const;
  // Writes ToJson() to `path`; false when the file cannot be written.
  bool Write(const std::string& path) const;

 private:
  std::vector<std::pair<std::string, nlohmann::ordered_json>> samples_;
};

}  // namespace mambabev::client
