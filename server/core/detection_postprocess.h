// From the model's decoded outputs to the FrameResult's: per-frame score threshold and count,
// class names, nuScenes default attributes, boxes in the global frame, and the end-to-end heads'
// forecasts and planned trajectories with their timestamps.
//
// Threading: pure functions.
#pragma once

#include <string>
#include <vector>

#include <ATen/core/Tensor.h>

#include "model/mambabev.h"
#include "server/core/frame.h"

namespace mambabev::server {

// `detections` (ego frame, descending score, CPU or any device) filtered to score >=
// options.score_threshold and the first options.max_detections (0: all). Each gets its class name
// (ClassNames()), the default attribute for its class and ego-frame speed hypot(vx, vy)
// (DefaultAttributeName, base/attributes.h), and, when options.want_global, its global box
// (BoxToGlobal with `ego_pose`).
//
// With options.want_forecasts (and detections.forecasts defined), each detection also gets its
// forecasts: one per mode, in the model's order (descending probability), points timed by `clock`.
struct FutureClock {
  int64_t frame_timestamp_us = 0;  // point t (0-based) is at frame_timestamp_us + (t + 1) * step_us
  int64_t step_us = 0;
};
std::vector<Detection> ToFrameDetections(const Detections& detections, const FrameOptions& options,
                                         const Pose& ego_pose, const FutureClock& clock = {});

// With request.options.want_plan: result.plan is the trajectory of request.command, and with
// want_all_plans result.all_plans holds all three in DrivingCommand order. `plan` is the planning
// head's [kDrivingCommands, steps, 2] output for this frame (ego frame, m). No-op without want_plan.
void AttachPlans(const at::Tensor& plan, const FrameRequest& request, const FutureClock& clock,
                 FrameResult& result);

// An ego-frame box in the global frame of pose T = ego -> global (rotation R, translation t):
// centre R * c + t; yaw the heading of R * (cos yaw, sin yaw, 0) in the global xy plane (yaw +
// the pose's yaw for a level pose); velocity the xy of R * (vx, vy, 0). Size unchanged.
Box3d BoxToGlobal(const Box3d& ego_box, const Pose& ego_pose);

}  // namespace mambabev::server
