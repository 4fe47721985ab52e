// Top-down (bird's-eye) plot of one frame in its ego frame: a metre grid, the ego box, ground-truth
// boxes, and the detections as oriented boxes with a heading line (centre to the front edge) and
// a velocity arrow (where the object is 1 s later); when the result has them, each detection's
// forecast modes and the planned ego trajectory.
//
// Image axes: ego x (forward) points up, ego y (left) points left; the ego origin is the image
// centre. Colours: detections orange, their velocity arrows cyan, ground truth green, ego white,
// grid grey, forecasts magenta (brighter and thicker for likelier modes), the plan yellow with a
// dot per future step.
//
// Threading: pure functions.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "mambabev/v1/mambabev.pb.h"
#include "scene/scene.h"

namespace mambabev::client {

struct BevPlotOptions {
  double half_range_m = 60.0;  // the plot spans [-half_range, half_range] in x and y
  double pixels_per_m = 8.0;
  double grid_m = 10.0;  // grid line spacing
};

// A box in the ego frame, as drawn.
struct BevBox {
  double x = 0.0, y = 0.0;  // centre
  double length = 0.0;      // along the heading
  double width = 0.0;
  double yaw = 0.0;          // heading, counter-clockwise from ego x
  double vx = 0.0, vy = 0.0;  // m/s; no arrow when both are 0 or either is NaN
};

// Future paths in the ego frame (m), each from the present position to its last point.
struct BevTrajectories {
  struct Mode {
    std::vector<cv::Point2d> points;  // from the detection's centre onwards
    double probability = 0.0;
  };
  std::vector<Mode> forecasts;
  std::vector<cv::Point2d> plan;  // from the ego origin onwards; empty: none
};

// The result's forecasts (modes of probability >= min_probability) and plan, ego frame.
BevTrajectories BevTrajectoriesFromResult(const v1::FrameResult& result, double min_probability = 0.05);

BevBox BevBoxFromDetection(const v1::Detection& detection);
BevBox BevBoxFromGroundTruth(const GroundTruthBox& box);

// The pixel of ego-frame point (x, y).
cv::Point2d BevPixel(const BevPlotOptions& options, double x, double y);
// Side of the square plot, pixels.
int BevPlotSize(const BevPlotOptions& options);

// The plot (CV_8UC3); `title` is written in the top-left corner.
cv::Mat RenderBev(const std::vector<BevBox>& detections, const std::vector<BevBox>& ground_truth,
                  const std::string& title, const BevPlotOptions& options = {},
                  const BevTrajectories& trajectories = {});

}  // namespace mambabev::client
