// The frame the BEV grid lies in (ModelConfig::bev_frame) and the CAN-bus layout the weights read
// (ModelConfig::can_bus_layout): what MambaBEV::forward does to its ego-frame inputs before the
// network runs and to its detections after, so that callers (the server, its clients) speak the
// ego frame and CanBusVector's layout whatever the weights were trained with.
//
// Under BevFrame::kLidar (BEVFormer's checkpoints) the grid, pc_range and the raw box codes are in
// the LiDAR frame L at lidar_to_ego: pixels = ego2img * lidar_to_ego * p_L, and a decoded box
// (mmdet3d v0.17's LiDAR box: heading = -yaw - pi/2), a forecast and a planned trajectory are
// turned back into the ego frame; BatchOutput's raw box_codes stay in the grid's frame.
// All functions are pure; tensors stay on the device of their inputs.
#pragma once

#include <torch/torch.h>

#include "model/core/config.h"
#include "model/mambabev.h"

namespace mambabev {

// lidar_to_ego of the config as a 4 x 4 float32 matrix (LiDAR frame -> ego frame, metres).
torch::Tensor LidarToEgoMatrix(const ModelConfig& config, const torch::Device& device);

// BEVFormer's can_bus from CanBusVector's: can_bus [B, 18] (CanBusVector's layout), cur_to_prev
// [B, 4, 4] between the ego frames, has_prev [B] bool. [0:3] becomes the global translation since
// the previous frame, R_prev * (translation of cur_to_prev) with R_prev = R_cur * R_rel^T (R_cur
// from [3:7]); [16] the patch angle, the yaw in [0, 2 pi); [17] the change of the patch angle in
// degrees, unwrapped as BEVFormer subtracts it (-346.25 for a left turn of 13.75 across yaw 0).
// Without history [0:3] and [17] are 0, as BEVFormer zeroes them. The rest is unchanged.
// Float32 out, computed in float64.
torch::Tensor BevFormerCanBus(const torch::Tensor& can_bus, const torch::Tensor& cur_to_prev,
                              const torch::Tensor& has_prev);

// The batch as the network reads it in the config's frame and layout: under kLidar, ego2img *
// lidar_to_ego and cur_to_prev between the LiDAR frames (conjugated by lidar_to_ego's rotation
// alone under alignment bevformer, since BEVFormer shifts by the ego's translation, ego2global,
// not the LiDAR's; by the whole transform under rigid); under kBevFormer, BevFormerCanBus. The
// other tensors are shared with `input`.
BatchInput InGridFrame(const BatchInput& input, const ModelConfig& config);

// Detections decoded in the LiDAR frame (boxes [K, 9]: centre, w, l, h, mmdet3d v0.17 yaw,
// velocity) -> the ego frame: centre R p + t, heading of (cos h, sin h, 0) turned by R with
// h = -yaw - pi/2, velocity R v, forecast positions (x, y, 0) -> R p + t. Sizes, scores and
// labels are unchanged.
Detections DetectionsToEgo(const Detections& lidar, const ModelConfig& config);

// Ground positions [..., 2] (x, y at z = 0) in the LiDAR frame -> the ego frame's (x, y):
// the planning head's trajectories under kLidar.
torch::Tensor GroundPointsToEgo(const torch::Tensor& lidar_xy, const ModelConfig& config);

}  // namespace mambabev
