// Motion forecasting metrics as VAD computes them (minADE, minFDE, MR, EPA), per group:
// "vehicle" (car, truck, bus, trailer; VAD calls this group "car") and "pedestrian".
//
// Per sample: predictions with score > score_threshold are matched to ground truth by an exact
// Hungarian assignment on BEV centre distance; pairs involving a non-dynamic class (dynamic:
// car, truck, bus, trailer, motorcycle, bicycle, pedestrian) or farther than match_dist_m are
// not matches. Then, per ground-truth box of a group with n valid future steps:
//   n == 6           -> counts in num_gt (EPA's denominator)
//   matched, n > 0   -> minADE term: min over modes of the mean distance over the n steps
//   matched, n == 6  -> minFDE term: min over modes of the distance at step 6; a hit if
//                       <= miss_threshold_m, else a miss
// and each unmatched prediction of a group is a false positive of that group.
// minADE = sum / num_ade, minFDE = sum / num_fde, MR = misses / num_fde,
// EPA = (hits - fp_weight * false_positives) / num_gt; NaN where the denominator is 0.
// Pure functions, thread-compatible.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "scene/json_cursor.h"
#include "scene/scene.h"
#include "tools/eval/e2e_predictions.h"

namespace mambabev {

struct MotionConfig {
  double score_threshold = 0.6;   // predictions with score > this take part
  double match_dist_m = 2.0;      // Hungarian pairs farther than this are not matches
  double miss_threshold_m = 2.0;  // minFDE above this is a miss
  double fp_weight = 0.5;         // EPA penalty per unmatched prediction
};

struct MotionGroupMetrics {
  double min_ade_m = 0.0, min_fde_m = 0.0, miss_rate = 0.0, epa = 0.0;
  int64_t num_gt = 0;   // ground truth with a full (6-step) future
  int64_t num_ade = 0;  // matched ground truth with >= 1 valid step
  int64_t num_fde = 0;  // matched ground truth with a full future
  int64_t hits = 0, misses = 0, false_positives = 0;
  double ade_sum_m = 0.0, fde_sum_m = 0.0;
};

struct MotionMetrics {
  MotionGroupMetrics vehicle;
  MotionGroupMetrics pedestrian;
};

struct MotionSample {
  std::vector<GroundTruthBox> gt;  // centre_ego, class and future are used
  std::vector<PredictedAgent> pred;
};

MotionMetrics EvaluateMotion(const std::vector<MotionSample>& samples,
                             const MotionConfig& config = {});

// {"vehicle": {min_ade, min_fde, miss_rate, epa, num_gt, ...}, "pedestrian": {...}, "config"}.
Json MotionMetricsToJson(const MotionMetrics& metrics, const MotionConfig& config);
std::string FormatMotionSummary(const MotionMetrics& metrics);

}  // namespace mambabev
