// What a training run shows and keeps: a CSV row per step, a progress line, and the loss curve
// as a PNG.
//
// CSV columns: step, lr, loss, loss_cls, loss_box (the last decoder layer's parts), loss_motion,
// loss_mode, loss_plan (the end-to-end heads' parts, 0 without the heads), num_gt, grad_norm,
// skipped (0/1), seconds (wall time of the step).
//
// Threading: one thread at a time.
#pragma once

#include <cstdint>
#include <fstream>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "train/trainer.h"

namespace mambabev {

struct LossPoint {
  int64_t step = 0;
  double loss = 0.0, loss_cls = 0.0, loss_box = 0.0;
  double loss_motion = 0.0, loss_mode = 0.0, loss_plan = 0.0;
};

class LossCsv {
 public:
  // Opens `path` for appending. Rows of an existing file with a step below `keep_below_step`
  // are kept (a resumed run continues its file; later rows, from after the checkpoint, are
  // dropped); 0 starts a new file. Internal naming the path when it cannot be written.
  static absl::StatusOr<LossCsv> Open(const std::string& path, int64_t keep_below_step);

  absl::Status Append(const StepReport& report, double seconds);
  // Every non-skipped row, in step order (kept rows first).
  const std::vector<LossPoint>& points() const { return points_; }

 private:
  LossCsv(std::string path, std::vector<LossPoint> points)
      : path_(std::move(path)), points_(std::move(points)) {}

  std::string path_;
  std::ofstream out_;
  std::vector<LossPoint> points_;
};

// "step 120/1000  loss 12.34 (cls 1.02 box 2.31)  gt 38  lr 1.9e-04  2.1 steps/s  ETA 7m01s",
// with the end-to-end heads "(cls 1.02 box 2.31 motion 0.52 mode 0.11 plan 0.20)".
std::string ProgressLine(const StepReport& report, int64_t total_steps, double steps_per_s);

// Total, classification and box loss (last layer), and the end-to-end parts where any is not 0,
// against the step, on a white canvas with
// axes labelled by the ranges. Internal when the file cannot be written; InvalidArgument for
// no points.
absl::Status WriteLossCurvePng(const std::vector<LossPoint>& points, const std::string& path);

}  // namespace mambabev
