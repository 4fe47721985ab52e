#include "train/detection_targets.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "absl/strings/str_cat.h"

namespace mambabev {
namespace {

static_assert(static_cast<int>(DrivingCommand::kTurnRight) == 0 &&
                  static_cast<int>(DrivingCommand::kTurnLeft) == 1 &&
                  static_cast<int>(DrivingCommand::kGoStraight) == 2 && kDrivingCommands == 3,
              "scene commands must index the planning head's trajectories");

// Index of `name` in the model's class order, or -1.
int64_t ModelClassIndex(const std::string& name) {
  const auto& names = ClassNames();
  const auto it = std::find(names.begin(), names.end(), name);
  return it == names.end() ? -1 : static_cast<int64_t>(it - names.begin());
}

bool InsideBevRange(const GroundTruthBox& box, const ModelConfig& config) {
  const auto& r = config.pc_range;
  const double x = box.center_ego[0], y = box.center_ego[1];
  return x > r[0] && y > r[1] && x < r[3] && y < r[4];
}

float FiniteOrZero(double v) { return std::isfinite(v) ? static_cast<float>(v) : 0.0f; }

// Appends the future's positions minus `origin` (zeros where invalid) and its valid mask.
void AppendFuture(const std::optional<FutureTrajectory>& f, double origin_x, double origin_y,
                  std::vector<float>* future, std::vector<uint8_t>* valid) {
  for (size_t t = 0; t < static_cast<size_t>(kFutureSteps); ++t) {
    const bool step_valid = f.has_value() && f->valid[t];
    if (step_valid) {
      future->push_back(static_cast<float>(f->xy[t][0] - origin_x));
      future->push_back(static_cast<float>(f->xy[t][1] - origin_y));
    } else {
      future->insert(future->end(), {0.0f, 0.0f});
    }
    valid->push_back(step_valid ? 1 : 0);
  }
}

}  // namespace

TargetCounts& TargetCounts::operator+=(const TargetCounts& other) {
  kept += other.kept;
  out_of_range += other.out_of_range;
  without_points += other.without_points;
  unknown_velocity += other.unknown_velocity;
  return *this;
}

std::array<float, 10> BoxCode(const GroundTruthBox& box) {
  return {static_cast<float>(box.center_ego[0]),
          static_cast<float>(box.center_ego[1]),
          static_cast<float>(std::log(box.size_wlh[0])),
          static_cast<float>(std::log(box.size_wlh[1])),
          static_cast<float>(box.center_ego[2]),
          static_cast<float>(std::log(box.size_wlh[2])),
          static_cast<float>(std::sin(box.yaw_ego)),
          static_cast<float>(std::cos(box.yaw_ego)),
          FiniteOrZero(box.velocity_ego[0]),
          FiniteOrZero(box.velocity_ego[1])};
}

PlanningTarget MakePlanningTarget(const Frame& frame) {
  std::vector<float> future;
  std::vector<uint8_t> valid;
  AppendFuture(frame.ground_truth.has_value() ? frame.ground_truth->ego_future : std::nullopt,
               0.0, 0.0, &future, &valid);
  PlanningTarget target;
  target.future = torch::tensor(future, torch::kFloat32).reshape({kFutureSteps, 2});
  target.valid = torch::tensor(valid, torch::kUInt8).to(torch::kBool);
  target.command = static_cast<int64_t>(frame.command);
  return target;
}

absl::StatusOr<DetectionTargets> MakeDetectionTargets(const std::vector<GroundTruthBox>& boxes,
                                                      const ModelConfig& config,
                                                      TargetCounts* counts) {
  TargetCounts local;
  std::vector<int64_t> labels;
  std::vector<float> codes, future;
  std::vector<uint8_t> future_valid;
  for (size_t i = 0; i < boxes.size(); ++i) {
    const GroundTruthBox& box = boxes[i];
    const int64_t label = ModelClassIndex(box.class_name);
    if (label < 0) {
      return absl::InvalidArgumentError(absl::StrCat("boxes[", i, "].class_name: \"",
                                                     box.class_name,
                                                     "\" is not one of the model's classes"));
    }
    if (!InsideBevRange(box, config)) {
      ++local.out_of_range;
      continue;
    }
    if (box.NumPoints() == 0) {
      ++local.without_points;
      continue;
    }
    if (!std::isfinite(box.velocity_ego[0]) || !std::isfinite(box.velocity_ego[1])) {
      ++local.unknown_velocity;
    }
    ++local.kept;
    labels.push_back(label);
    const std::array<float, 10> code = BoxCode(box);
    codes.insert(codes.end(), code.begin(), code.end());
    AppendFuture(box.future, box.center_ego[0], box.center_ego[1], &future, &future_valid);
  }
  if (counts != nullptr) *counts = local;
  DetectionTargets targets;
  const auto g = static_cast<int64_t>(labels.size());
  targets.labels = torch::tensor(labels, torch::kInt64).reshape({g});
  targets.codes = torch::tensor(codes, torch::kFloat32).reshape({g, 10});
  targets.future = torch::tensor(future, torch::kFloat32).reshape({g, kFutureSteps, 2});
  targets.future_valid =
      torch::tensor(future_valid, torch::kUInt8).reshape({g, kFutureSteps}).to(torch::kBool);
  return targets;
}

}  // namespace mambabev
