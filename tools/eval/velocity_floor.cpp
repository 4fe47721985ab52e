#include "tools/eval/velocity_floor.h"

#include <cmath>
#include <limits>

#include "base/attributes.h"
#include "scene/geometry.h"

namespace mambabev {

namespace {

double Speed(const DetectionBox& box) { return std::hypot(box.velocity[0], box.velocity[1]); }

// False for a NaN velocity (the devkit has none for the box).
bool Moves(const DetectionBox& box) { return Speed(box) > kMovingSpeedMps; }

}  // namespace

ClassSpeeds MeanMovingSpeeds(const std::vector<DetectionSample>& train) {
  ClassSpeeds speeds;
  std::array<double, kNumDetectionClasses> sum{};
  for (const DetectionSample& sample : train) {
    for (const DetectionBox& box : sample.gt) {
      if (!Moves(box)) continue;
      sum[box.class_index] += Speed(box);
      ++speeds.moving_boxes[box.class_index];
    }
  }
  for (int c = 0; c < kNumDetectionClasses; ++c) {
    if (speeds.moving_boxes[c] > 0) {
      speeds.mean_mps[c] = sum[c] / static_cast<double>(speeds.moving_boxes[c]);
    }
  }
  return speeds;
}

Vec2 AppearanceVelocity(const ClassSpeeds& speeds, const DetectionBox& box) {
  if (!Moves(box)) return {0.0, 0.0};
  const double yaw = QuaternionYaw(box.rotation);
  const double speed = speeds.mean_mps[box.class_index];
  return {speed * std::cos(yaw), speed * std::sin(yaw)};
}

std::array<ClassVelocityFloor, kNumDetectionClasses> VelocityFloor(
    const ClassSpeeds& speeds, std::vector<DetectionSample> heldout, const DetectionConfig& config) {
  FilterCounts gt_counts, pred_counts;
  FilterSamples(config, &heldout, &gt_counts, &pred_counts);
  std::array<double, kNumDetectionClasses> sum{};
  std::array<ClassVelocityFloor, kNumDetectionClasses> floor{};
  for (const DetectionSample& sample : heldout) {
    for (const DetectionBox& box : sample.gt) {
      if (!std::isfinite(box.velocity[0]) || !std::isfinite(box.velocity[1])) continue;
      const Vec2 guess = AppearanceVelocity(speeds, box);
      sum[box.class_index] += std::hypot(guess[0] - box.velocity[0], guess[1] - box.velocity[1]);
      ++floor[box.class_index].boxes;
    }
  }
  for (int c = 0; c < kNumDetectionClasses; ++c) {
    floor[c].ave_mps = floor[c].boxes > 0 ? sum[c] / static_cast<double>(floor[c].boxes)
                                          : std::numeric_limits<double>::quiet_NaN();
  }
  return floor;
}

}  // namespace mambabev
