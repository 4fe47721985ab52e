#include "server/core/detection_postprocess.h"

#include <torch/torch.h>

#include <cmath>
#include <stdexcept>

#include "base/attributes.h"
#include "model/core/config.h"
#include "model/core/ego_motion.h"

namespace mambabev::server {

namespace {

std::array<double, 3> Rotate(const Mat4& m, double x, double y, double z) {
  std::array<double, 3> out{};
  for (size_t i = 0; i < 3; ++i) out[i] = m[i][0] * x + m[i][1] * y + m[i][2] * z;
  return out;
}

// Points of one trajectory: xy [steps, 2] (ego frame, m, double accessor) timed by `clock`.
std::vector<TrajectoryPoint> ToPoints(const at::TensorAccessor<double, 2>& xy, bool want_global,
                                      const Mat4& ego_to_global, const FutureClock& clock) {
  std::vector<TrajectoryPoint> points;
  for (int64_t t = 0; t < xy.size(0); ++t) {
    TrajectoryPoint p;
    p.timestamp_us = clock.frame_timestamp_us + (t + 1) * clock.step_us;
    p.ego = {xy[t][0], xy[t][1]};
    if (want_global) {
      const auto g = Rotate(ego_to_global, xy[t][0], xy[t][1], 0.0);
      p.global = std::array<double, 2>{g[0] + ego_to_global[0][3], g[1] + ego_to_global[1][3]};
    }
    points.push_back(p);
  }
  return points;
}

}  // namespace

Box3d BoxToGlobal(const Box3d& ego_box, const Pose& ego_pose) {
  const Mat4 m = PoseMatrix(ego_pose);
  Box3d out = ego_box;
  const auto& c = ego_box.center;
  out.center = Rotate(m, c[0], c[1], c[2]);
  for (size_t i = 0; i < 3; ++i) out.center[i] += m[i][3];
  const auto heading = Rotate(m, std::cos(ego_box.yaw), std::sin(ego_box.yaw), 0.0);
  out.yaw = std::atan2(heading[1], heading[0]);
  const auto v = Rotate(m, ego_box.velocity[0], ego_box.velocity[1], 0.0);
  out.velocity = {v[0], v[1]};
  return out;
}

std::vector<Detection> ToFrameDetections(const Detections& detections, const FrameOptions& options,
                                         const Pose& ego_pose, const FutureClock& clock) {
  const torch::Tensor boxes = detections.boxes.to(torch::kCPU, torch::kDouble).contiguous();
  const torch::Tensor scores = detections.scores.to(torch::kCPU, torch::kFloat).contiguous();
  const torch::Tensor labels = detections.labels.to(torch::kCPU, torch::kLong).contiguous();
  const auto b = boxes.accessor<double, 2>();
  const auto s = scores.accessor<float, 1>();
  const auto l = labels.accessor<int64_t, 1>();
  const auto& names = ClassNames();
  const bool forecasts = options.want_forecasts && detections.forecasts.defined();
  const torch::Tensor modes =
      forecasts ? detections.forecasts.to(torch::kCPU, torch::kDouble).contiguous() : torch::Tensor();
  const torch::Tensor mode_scores =
      forecasts ? detections.forecast_scores.to(torch::kCPU, torch::kFloat).contiguous() : torch::Tensor();
  const Mat4 ego_to_global = PoseMatrix(ego_pose);
  std::vector<Detection> out;
  for (int64_t i = 0; i < scores.size(0); ++i) {
    if (options.max_detections > 0 && static_cast<int>(out.size()) >= options.max_detections) break;
    if (s[i] < options.score_threshold) continue;
    Detection d;
    d.label = static_cast<int>(l[i]);
    d.class_name = d.label >= 0 && d.label < static_cast<int>(names.size())
                       ? names[static_cast<size_t>(d.label)]
                       : "";
    d.score = s[i];
    d.ego.center = {b[i][0], b[i][1], b[i][2]};
    d.ego.size = {b[i][3], b[i][4], b[i][5]};
    d.ego.yaw = b[i][6];
    d.ego.velocity = {b[i][7], b[i][8]};
    d.attribute = DefaultAttributeName(d.class_name, std::hypot(b[i][7], b[i][8]));
    if (options.want_global) d.global = BoxToGlobal(d.ego, ego_pose);
    if (forecasts) {
      const auto m = modes.accessor<double, 4>();
      const auto p = mode_scores.accessor<float, 2>();
      for (int64_t k = 0; k < m.size(1); ++k)
        d.forecasts.push_back({p[i][k], ToPoints(m[i][k], options.want_global, ego_to_global, clock)});
    }
    out.push_back(std::move(d));
  }
  return out;
}

void AttachPlans(const at::Tensor& plan, const FrameRequest& request, const FutureClock& clock,
                 FrameResult& result) {
  if (!request.options.want_plan) return;
  if (!plan.defined()) throw std::invalid_argument("the model returned no plan");
  const torch::Tensor xy = plan.to(torch::kCPU, torch::kDouble).contiguous();
  const auto a = xy.accessor<double, 3>();
  if (a.size(0) != kDrivingCommands) throw std::invalid_argument("plan: expected one trajectory per command");
  const Mat4 ego_to_global = PoseMatrix(request.ego_pose);
  for (int64_t k = 0; k < kDrivingCommands; ++k) {
    PlannedTrajectory trajectory{static_cast<DrivingCommand>(k),
                                 ToPoints(a[k], request.options.want_global, ego_to_global, clock)};
    if (trajectory.command == request.command) result.plan = trajectory;
    if (request.options.want_all_plans) result.all_plans.push_back(std::move(trajectory));
  }
}

}  // namespace mambabev::server
