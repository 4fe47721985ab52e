// Ground truth of one scene frame as the detection head's training targets: class indices into
// ClassNames() and box codes in the layout the head predicts; with each box, its future (the
// motion head's target).
//
// Box code (model/head/prediction_branches.h, BoxCodesFromBranch), ego frame of the frame
// (x forward, y left, z up):
//   [cx, cy, log w, log l, cz, log h, sin yaw, cos yaw, vx, vy]
// centre in metres (the box's geometric centre, BEVFormer's gravity_center), sizes in metres,
// yaw of the box's length axis from ego x (rad, counter-clockwise), velocity in m/s. This is
// BEVFormer's normalize_bbox (projects/mmdet3d_plugin/core/bbox/util.py) on ego-frame boxes.
//
// Boxes kept, as BEVFormer's training pipeline keeps them (projects/configs/bevformer/
// bevformer_tiny.py: ObjectRangeFilter on point_cloud_range, use_valid_flag=True):
//   - the centre lies strictly inside the BEV range: x_min < cx < x_max and y_min < cy < y_max
//     (mmdet3d's in_range_bev; z is not checked);
//   - the box has lidar + radar points, or an unknown count (num_points != 0).
// Unknown velocities (NaN in the scene) become 0, as mmdet3d's NuScenesDataset.get_ann_info
// does.
//
// Box futures (end_to_end_loss.h): the box centre's future positions minus its current centre,
// x and y in the frame's ego frame (m), at kFutureStepS, 2 * kFutureStepS, ... (scene/scene.h);
// VAD's agent-centric trajectory targets (tools/data_converter/vad_nuscenes_converter.py,
// hustvl/VAD). A box without a future has no valid step. Threading: pure functions.
#pragma once

#include <torch/torch.h>

#include <array>
#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "model/core/config.h"
#include "scene/scene.h"

namespace mambabev {

struct DetectionTargets {
  torch::Tensor labels;  // [G] int64, index into ClassNames()
  torch::Tensor codes;   // [G, 10] float32, the box code above
  torch::Tensor future;        // [G, kFutureSteps, 2] float32: future minus centre (m)
  torch::Tensor future_valid;  // [G, kFutureSteps] bool, a prefix per box

  int64_t size() const { return labels.size(0); }
};

// What the filters above did to one frame's boxes.
struct TargetCounts {
  int64_t kept = 0;
  int64_t out_of_range = 0;      // centre outside the BEV range
  int64_t without_points = 0;    // lidar + radar == 0
  int64_t unknown_velocity = 0;  // kept boxes whose velocity was NaN (set to 0)

  TargetCounts& operator+=(const TargetCounts& other);
};

// Box code of one box from its ego-frame fields (NaN velocity components become 0).
std::array<float, 10> BoxCode(const GroundTruthBox& box);

// The planning head's target of one frame (VAD's ego_fut_trajs, ego_fut_masks, ego_fut_cmd):
// the ego's future positions in the frame's ego frame (the ego at the origin now), and the
// frame's command (DrivingCommand's values index the planning head's trajectories).
struct PlanningTarget {
  torch::Tensor future;  // [kFutureSteps, 2] float32 (m); 0 where invalid
  torch::Tensor valid;   // [kFutureSteps] bool, a prefix; none valid without an ego future
  int64_t command = 2;   // index into the planning head's trajectories (kDrivingCommands order)
};

// A frame without ground truth has no ego future, hence no valid step.
PlanningTarget MakePlanningTarget(const Frame& frame);

// The targets of one frame's boxes, on the CPU. `counts`, when given, receives what the filters
// did. InvalidArgument naming boxes[i].class_name for a class the model does not know.
absl::StatusOr<DetectionTargets> MakeDetectionTargets(const std::vector<GroundTruthBox>& boxes,
                                                      const ModelConfig& config,
                                                      TargetCounts* counts = nullptr);

}  // namespace mambabev
