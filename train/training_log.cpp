#include "train/training_log.h"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"

namespace mambabev {
namespace {

constexpr char kHeader[] =
    "step,lr,loss,loss_cls,loss_box,loss_motion,loss_mode,loss_plan,num_gt,grad_norm,skipped,seconds";
constexpr size_t kColumns = 12;
constexpr size_t kSkippedColumn = 10;

// The kept rows of an existing CSV (lines whose step < keep_below_step), and their points.
void ReadKeptRows(const std::string& path, int64_t keep_below_step, std::vector<std::string>* rows,
                  std::vector<LossPoint>* points) {
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    const std::vector<std::string> f = absl::StrSplit(line, ',');
    LossPoint p;
    if (f.size() != kColumns || !absl::SimpleAtoi(f[0], &p.step) || p.step >= keep_below_step)
      continue;
    rows->push_back(line);
    if (f[kSkippedColumn] == "1") continue;
    if (absl::SimpleAtod(f[2], &p.loss) && absl::SimpleAtod(f[3], &p.loss_cls) &&
        absl::SimpleAtod(f[4], &p.loss_box) && absl::SimpleAtod(f[5], &p.loss_motion) &&
        absl::SimpleAtod(f[6], &p.loss_mode) && absl::SimpleAtod(f[7], &p.loss_plan))
      points->push_back(p);
  }
}

std::string Duration(double seconds) {
  const auto s = static_cast<int64_t>(std::max(0.0, seconds));
  if (s >= 3600) return absl::StrFormat("%dh%02dm", s / 3600, s / 60 % 60);
  return absl::StrFormat("%dm%02ds", s / 60, s % 60);
}

}  // namespace

absl::StatusOr<LossCsv> LossCsv::Open(const std::string& path, int64_t keep_below_step) {
  std::vector<std::string> rows;
  std::vector<LossPoint> points;
  if (keep_below_step > 0) ReadKeptRows(path, keep_below_step, &rows, &points);
  LossCsv csv(path, std::move(points));
  csv.out_.open(path, std::ios::trunc);
  csv.out_ << kHeader << "\n";
  for (const std::string& row : rows) csv.out_ << row << "\n";
  csv.out_.flush();
  if (!csv.out_) return absl::InternalError(absl::StrCat("cannot write ", path));
  return absl::StatusOr<LossCsv>(std::move(csv));
}

absl::Status LossCsv::Append(const StepReport& r, double seconds) {
  out_ << absl::StrFormat("%d,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%d,%.9g,%d,%.4f\n", r.iteration,
                          r.lr, r.loss, r.loss_cls, r.loss_box, r.loss_motion, r.loss_mode,
                          r.loss_plan, r.num_gt, r.grad_norm, r.skipped ? 1 : 0, seconds);
  out_.flush();
  if (!out_) return absl::InternalError(absl::StrCat("cannot write ", path_));
  if (!r.skipped) {
    points_.push_back(LossPoint{r.iteration, r.loss, r.loss_cls, r.loss_box, r.loss_motion,
                                r.loss_mode, r.loss_plan});
  }
  return absl::OkStatus();
}

std::string ProgressLine(const StepReport& r, int64_t total_steps, double steps_per_s) {
  const double eta = steps_per_s > 0.0
                         ? static_cast<double>(total_steps - r.iteration - 1) / steps_per_s
                         : 0.0;
  const std::string end_to_end =
      r.end_to_end ? absl::StrFormat(" motion %.4f mode %.4f plan %.4f", r.loss_motion, r.loss_mode,
                                     r.loss_plan)
                   : "";
  return absl::StrFormat(
      "step %d/%d  loss %.4f (cls %.4f box %.4f%s)  gt %d  lr %.2e  %.2f steps/s  ETA %s%s",
      r.iteration + 1, total_steps, r.loss, r.loss_cls, r.loss_box, end_to_end, r.num_gt, r.lr,
      steps_per_s, Duration(eta), r.skipped ? "  SKIPPED" : "");
}

absl::Status WriteLossCurvePng(const std::vector<LossPoint>& points, const std::string& path) {
  if (points.empty()) return absl::InvalidArgumentError("no loss points to plot");
  constexpr int kWidth = 900, kHeight = 480, kLeft = 70, kRight = 20, kTop = 30, kBottom = 40;
  cv::Mat image(kHeight, kWidth, CV_8UC3, cv::Scalar(255, 255, 255));
  const double x0 = static_cast<double>(points.front().step);
  const double x1 = std::max(x0 + 1.0, static_cast<double>(points.back().step));
  double y1 = 0.0;
  for (const LossPoint& p : points) y1 = std::max(y1, p.loss);
  y1 = y1 > 0.0 ? y1 * 1.05 : 1.0;
  const auto to_pixel = [&](double step, double value) {
    const double u = (step - x0) / (x1 - x0), v = std::clamp(value / y1, 0.0, 1.0);
    return cv::Point(kLeft + static_cast<int>(u * (kWidth - kLeft - kRight)),
                     kHeight - kBottom - static_cast<int>(v * (kHeight - kTop - kBottom)));
  };
  const cv::Scalar axis(0, 0, 0);
  cv::line(image, to_pixel(x0, 0.0), to_pixel(x1, 0.0), axis);
  cv::line(image, to_pixel(x0, 0.0), to_pixel(x0, y1), axis);
  const auto text = [&](const std::string& s, cv::Point at, cv::Scalar colour) {
    cv::putText(image, s, at, cv::FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv::LINE_AA);
  };
  text(absl::StrFormat("%.3g", y1), cv::Point(5, kTop + 5), axis);
  text("0", cv::Point(kLeft - 15, kHeight - kBottom), axis);
  text(absl::StrCat("step ", points.front().step), cv::Point(kLeft, kHeight - 15), axis);
  text(absl::StrCat("step ", points.back().step), cv::Point(kWidth - kRight - 90, kHeight - 15), axis);

  struct Series {
    const char* name;
    double LossPoint::*field;
    cv::Scalar colour;  // BGR
  };
  const Series series[] = {{"loss (all layers)", &LossPoint::loss, cv::Scalar(0, 0, 0)},
                           {"cls (last layer)", &LossPoint::loss_cls, cv::Scalar(200, 80, 0)},
                           {"box (last layer)", &LossPoint::loss_box, cv::Scalar(0, 120, 230)},
                           {"motion", &LossPoint::loss_motion, cv::Scalar(0, 160, 0)},
                           {"mode", &LossPoint::loss_mode, cv::Scalar(160, 0, 160)},
                           {"plan", &LossPoint::loss_plan, cv::Scalar(0, 0, 200)}};
  for (size_t s = 0; s < std::size(series); ++s) {
    const bool all_zero = std::all_of(points.begin(), points.end(), [&](const LossPoint& p) {
      return p.*series[s].field == 0.0;
    });
    if (all_zero) continue;
    std::vector<cv::Point> line;
    for (const LossPoint& p : points)
      line.push_back(to_pixel(static_cast<double>(p.step), p.*series[s].field));
    cv::polylines(image, line, /*isClosed=*/false, series[s].colour, 1, cv::LINE_AA);
    text(series[s].name, cv::Point(kWidth - 200, kTop + 18 * static_cast<int>(s + 1)),
         series[s].colour);
  }
  if (!cv::imwrite(path, image)) return absl::InternalError(absl::StrCat("cannot write ", path));
  return absl::OkStatus();
}

}  // namespace mambabev
