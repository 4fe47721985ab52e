// Output of the detection evaluation: the devkit's metrics_summary.json layout and its printed
// summary table. NaN (undefined TP errors) is written as JSON null (strict JSON; the devkit's
// Python writes the non-standard NaN token). Pure functions.
#pragma once

#include <string>

#include "absl/status/status.h"
#include "scene/json_cursor.h"
#include "tools/eval/detection_eval.h"

namespace mambabev {

// Keys: label_aps {class: {"0.5": ap, "1.0": .., "2.0": .., "4.0": ..}}, mean_dist_aps, mean_ap,
// label_tp_errors {class: {trans_err, ..}}, tp_errors, tp_scores, nd_score, eval_time, cfg,
// plus filter_counts (boxes kept by each filter stage, ground truth and predictions).
Json DetectionMetricsToJson(const DetectionMetrics& metrics);

// mAP, mATE .. mAAE, NDS, eval time, then per class: AP, ATE, ASE, AOE, AVE, AAE and the AP at
// each distance threshold (3 decimals; "nan" for undefined errors).
std::string FormatDetectionSummary(const DetectionMetrics& metrics);

// One PNG per class, <dir>/<class>_pr.png: precision against recall for each threshold, the
// min_recall / min_precision lines, AP in the legend. Creates dir.
absl::Status WritePrPlots(const DetectionMetrics& metrics, const std::string& dir);

}  // namespace mambabev
