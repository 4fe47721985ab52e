// nuScenes detection metrics (devkit nuscenes/eval/detection, config detection_cvpr_2019), computed
// the way the devkit computes them:
//   filter (class range from the ego pose, zero-point ground truth, bicycle racks)
//   -> per class and distance threshold: greedy centre-distance matching by descending score
//   -> 101-point interpolated precision, AP with min_recall / min_precision
//   -> TP errors at 2 m: cumulative means of the matched pairs' errors, resampled on the recall
//      grid through the confidence (as the devkit), averaged from recall 0.11 to the max recall
//   -> mAP, mean TP errors (NaN-skipping mean over classes), NDS.
// Definitions: ../../docs/evaluation.md and /work/shared/design/metrics.md. Pure functions,
// thread-compatible.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "scene/geometry.h"
#include "scene/scene.h"

namespace mambabev {

inline constexpr int kNumTpMetrics = 5;
enum TpMetric : int { kTransErr = 0, kScaleErr, kOrientErr, kVelErr, kAttrErr };
// "trans_err", "scale_err", "orient_err", "vel_err", "attr_err" (devkit TP_METRICS order).
const std::array<std::string, kNumTpMetrics>& TpMetricNames();
// 101 recall points, linspace(0, 1, 101).
inline constexpr int kRecallPoints = 101;

// A ground-truth or predicted box in the global frame (devkit DetectionBox).
struct DetectionBox {
  int class_index = 0;  // into DetectionClassNames()
  Vec3 translation{};   // centre, global (m)
  Vec3 size_wlh{};      // > 0
  Quat rotation{1.0, 0.0, 0.0, 0.0};
  Vec2 velocity{};             // global m/s; NaN allowed for ground truth
  std::string attribute_name;  // "" = none
  double score = 0.0;          // predictions only
  int num_pts = -1;            // ground truth: lidar + radar points, -1 unknown (never filtered)
  double ego_dist = 0.0;       // xy distance to the ego pose, set by FilterSamples
};

// One keyframe: its ground truth and predictions.
struct DetectionSample {
  std::string token;
  Vec3 ego_translation{};  // ego pose translation (nuScenes: the LIDAR_TOP keyframe's ego pose)
  std::vector<RackBox> bicycle_racks;
  std::vector<DetectionBox> gt;
  std::vector<DetectionBox> pred;
};

struct DetectionConfig {
  // Evaluation radius per class (m), DetectionClassNames() order.
  std::array<double, kNumDetectionClasses> class_range_m = {50, 50, 50, 50, 50, 40, 40, 40, 30, 30};
  std::vector<double> dist_ths_m = {0.5, 1.0, 2.0, 4.0};  // matching thresholds for AP
  double dist_th_tp_m = 2.0;  // threshold whose matches give the TP errors; one of dist_ths_m
  double min_recall = 0.1;
  double min_precision = 0.1;
  int max_boxes_per_sample = 500;  // more predictions in one sample is an input error
  double mean_ap_weight = 5.0;
};

// Devkit DetectionMetricData: curves on the recall grid.
struct MetricCurve {
  std::array<double, kRecallPoints> recall{};
  std::array<double, kRecallPoints> precision{};
  std::array<double, kRecallPoints> confidence{};
  std::array<std::array<double, kRecallPoints>, kNumTpMetrics> errors{};

  // Zero precision and confidence, errors 1 (no ground truth, no predictions or no match).
  static MetricCurve NoPredictions();
  // Index of the last non-zero confidence (0 if none): the max recall reached.
  int MaxRecallIndex() const;
};

// Boxes kept by each filter stage, summed over samples (the devkit's verbose counts).
struct FilterCounts {
  int64_t total = 0, after_distance = 0, after_points = 0, after_bike_rack = 0;
};

struct DetectionMetrics {
  DetectionConfig config;
  std::array<std::vector<double>, kNumDetectionClasses> label_aps;  // [class][threshold]
  std::array<std::array<double, kNumTpMetrics>, kNumDetectionClasses>
      label_tp_errors{};  // NaN: n/a
  std::array<double, kNumDetectionClasses> mean_dist_aps{};
  double mean_ap = 0.0;
  std::array<double, kNumTpMetrics> tp_errors{};  // NaN-skipping mean over classes
  std::array<double, kNumTpMetrics> tp_scores{};  // max(0, 1 - tp_error)
  double nd_score = 0.0;
  double eval_time_s = 0.0;
  std::array<std::vector<MetricCurve>, kNumDetectionClasses> curves;  // [class][threshold]
  FilterCounts gt_counts, pred_counts;
};

// The devkit's filter_eval_boxes on ground truth and predictions: sets ego_dist, keeps boxes with
// ego_dist < class range, drops boxes with num_pts == 0, drops bicycle/motorcycle boxes whose
// centre lies in a bicycle rack. Returns the counts per stage.
void FilterSamples(const DetectionConfig& config, std::vector<DetectionSample>* samples,
                   FilterCounts* gt_counts, FilterCounts* pred_counts);

// Devkit accumulate(): matching and curves for one class and threshold over filtered samples.
// Predictions are taken by descending score; equal scores by descending position in the list of
// all predictions (samples in order, boxes in order), as Python's sorted(...)[::-1].
MetricCurve Accumulate(const std::vector<DetectionSample>& samples, int class_index,
                       double dist_th_m);
double CalcAp(const MetricCurve& curve, double min_recall, double min_precision);
double CalcTp(const MetricCurve& curve, double min_recall, int metric);

// Filters, accumulates and summarises. Preconditions (checked by the loaders): class indices in
// range, finite numbers except ground-truth velocity, sizes > 0, unit quaternions.
DetectionMetrics EvaluateDetection(std::vector<DetectionSample> samples,
                                   const DetectionConfig& config = {});

// numpy.interp(x, xp, fp, left, right) for non-decreasing xp (repeated values allowed), with
// numpy's exact choice of segment: the last j with xp[j] <= x.
double NumpyInterp(double x, const std::vector<double>& xp, const std::vector<double>& fp,
                   double left, double right);

}  // namespace mambabev
