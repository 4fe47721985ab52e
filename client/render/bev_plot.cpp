#include "client/render/bev_plot.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace mambabev::client {
namespace {

const cv::Scalar kBackground(30, 30, 30);
const cv::Scalar kGrid(70, 70, 70);
const cv::Scalar kAxis(110, 110, 110);
const cv::Scalar kEgo(255, 255, 255);
const cv::Scalar kGroundTruth(80, 200, 80);
const cv::Scalar kDetection(0, 150, 255);
const cv::Scalar kForecast(255, 0, 255);
const cv::Scalar kPlan(0, 230, 255);

// nuScenes ego vehicle (Renault Zoe) footprint, m.
constexpr double kEgoLength = 4.08;
constexpr double kEgoWidth = 1.73;

std::array<cv::Point, 4> Corners(const BevPlotOptions& options, const BevBox& box) {
  const double c = std::cos(box.yaw), s = std::sin(box.yaw);
  const double hl = box.length / 2.0, hw = box.width / 2.0;
  const std::array<std::array<double, 2>, 4> local = {{{hl, hw}, {hl, -hw}, {-hl, -hw}, {-hl, hw}}};
  std::array<cv::Point, 4> out;
  for (int i = 0; i < 4; ++i) {
    const double x = box.x + c * local[i][0] - s * local[i][1];
    const double y = box.y + s * local[i][0] + c * local[i][1];
    out[i] = BevPixel(options, x, y);
  }
  return out;
}

void DrawBox(cv::Mat& image, const BevPlotOptions& options, const BevBox& box,
             const cv::Scalar& colour, bool with_motion) {
  const std::array<cv::Point, 4> corners = Corners(options, box);
  cv::polylines(image, std::vector<cv::Point>(corners.begin(), corners.end()), true, colour, 2,
                cv::LINE_AA);
  const cv::Point centre = BevPixel(options, box.x, box.y);
  const cv::Point front = BevPixel(options, box.x + std::cos(box.yaw) * box.length / 2.0,
                                   box.y + std::sin(box.yaw) * box.length / 2.0);
  cv::line(image, centre, front, colour, 2, cv::LINE_AA);
  const bool has_velocity = std::isfinite(box.vx) && std::isfinite(box.vy) &&
                            (box.vx != 0.0 || box.vy != 0.0);
  if (with_motion && has_velocity) {
    cv::arrowedLine(image, centre, BevPixel(options, box.x + box.vx, box.y + box.vy),
                    cv::Scalar(255, 255, 0), 1, cv::LINE_AA, 0, 0.2);
  }
}

}  // namespace

BevBox BevBoxFromDetection(const v1::Detection& detection) {
  const v1::Box3d& b = detection.ego_box();
  return {b.center().x(), b.center().y(), b.length(), b.width(), b.yaw(),
          b.velocity().x(), b.velocity().y()};
}

BevBox BevBoxFromGroundTruth(const GroundTruthBox& box) {
  return {box.center_ego[0], box.center_ego[1], box.size_wlh[1], box.size_wlh[0],
          box.yaw_ego,       box.velocity_ego[0], box.velocity_ego[1]};
}

int BevPlotSize(const BevPlotOptions& options) {
  return static_cast<int>(std::lround(2.0 * options.half_range_m * options.pixels_per_m));
}

cv::Point2d BevPixel(const BevPlotOptions& options, double x, double y) {
  const double centre = BevPlotSize(options) / 2.0;
  return {centre - y * options.pixels_per_m, centre - x * options.pixels_per_m};
}

namespace {

void DrawPath(cv::Mat& image, const BevPlotOptions& options, const std::vector<cv::Point2d>& path,
              const cv::Scalar& colour, int thickness, bool dots) {
  for (size_t i = 1; i < path.size(); ++i) {
    cv::line(image, BevPixel(options, path[i - 1].x, path[i - 1].y),
             BevPixel(options, path[i].x, path[i].y), colour, thickness, cv::LINE_AA);
  }
  if (!dots) return;
  for (size_t i = 1; i < path.size(); ++i)
    cv::circle(image, BevPixel(options, path[i].x, path[i].y), thickness + 1, colour, cv::FILLED, cv::LINE_AA);
}

}  // namespace

BevTrajectories BevTrajectoriesFromResult(const v1::FrameResult& result, double min_probability) {
  BevTrajectories out;
  for (const v1::Detection& d : result.detections()) {
    for (const v1::Forecast& f : d.forecasts()) {
      if (f.probability() < min_probability) continue;
      BevTrajectories::Mode mode;
      mode.probability = f.probability();
      mode.points.emplace_back(d.ego_box().center().x(), d.ego_box().center().y());
      for (const v1::TrajectoryPoint& p : f.points())
        mode.points.emplace_back(p.ego_position().x(), p.ego_position().y());
      out.forecasts.push_back(std::move(mode));
    }
  }
  if (result.has_plan()) {
    out.plan.emplace_back(0.0, 0.0);
    for (const v1::TrajectoryPoint& p : result.plan().points())
      out.plan.emplace_back(p.ego_position().x(), p.ego_position().y());
  }
  return out;
}

namespace {

void DrawTrajectories(cv::Mat& image, const BevPlotOptions& options, const BevTrajectories& t) {
  for (const BevTrajectories::Mode& mode : t.forecasts) {
    const double p = std::clamp(mode.probability, 0.0, 1.0);
    DrawPath(image, options, mode.points, kForecast * (0.4 + 0.6 * p), p >= 0.5 ? 2 : 1, false);
  }
  DrawPath(image, options, t.plan, kPlan, 3, true);
}

}  // namespace

cv::Mat RenderBev(const std::vector<BevBox>& detections, const std::vector<BevBox>& ground_truth,
                  const std::string& title, const BevPlotOptions& options,
                  const BevTrajectories& trajectories) {
  const int size = BevPlotSize(options);
  cv::Mat image(size, size, CV_8UC3, kBackground);
  const int lines = static_cast<int>(std::floor(options.half_range_m / options.grid_m));
  for (int k = -lines; k <= lines; ++k) {
    const double m = k * options.grid_m;
    const cv::Scalar& colour = k == 0 ? kAxis : kGrid;
    cv::line(image, BevPixel(options, m, -options.half_range_m),
             BevPixel(options, m, options.half_range_m), colour, 1);
    cv::line(image, BevPixel(options, -options.half_range_m, m),
             BevPixel(options, options.half_range_m, m), colour, 1);
  }
  cv::putText(image, std::to_string(static_cast<int>(options.grid_m)) + " m grid",
              {8, size - 10}, cv::FONT_HERSHEY_SIMPLEX, 0.45, kAxis, 1, cv::LINE_AA);
  for (const BevBox& box : ground_truth) DrawBox(image, options, box, kGroundTruth, false);
  BevBox ego;
  ego.length = kEgoLength;
  ego.width = kEgoWidth;
  const std::array<cv::Point, 4> ego_corners = Corners(options, ego);
  cv::fillConvexPoly(image, ego_corners.data(), 4, kEgo, cv::LINE_AA);
  for (const BevBox& box : detections) DrawBox(image, options, box, kDetection, true);
  DrawTrajectories(image, options, trajectories);
  cv::putText(image, title, {8, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.55, kEgo, 1, cv::LINE_AA);
  return image;
}

}  // namespace mambabev::client
