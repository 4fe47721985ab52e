#include "model/grid_frame.h"

#include <cmath>

#include "base/rotation.h"

namespace mambabev {

namespace {

constexpr double kPi = 3.14159265358979323846;

// Rotation matrices [B, 3, 3] of unit quaternions q [B, 4] (w, x, y, z), float64.
torch::Tensor QuaternionMatrices(const torch::Tensor& q) {
  const torch::Tensor n = q / q.norm(2, -1, /*keepdim=*/true);
  const torch::Tensor w = n.select(1, 0), x = n.select(1, 1), y = n.select(1, 2), z = n.select(1, 3);
  const std::vector<torch::Tensor> rows = {
      1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
      2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
      2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
  return torch::stack(rows, -1).view({-1, 3, 3});
}

// BEVFormer's patch angle: the yaw in degrees, moved into [0, 360).
torch::Tensor PatchAngleDegrees(const torch::Tensor& yaw_rad) {
  const torch::Tensor degrees = yaw_rad * (180.0 / kPi);
  return torch::where(degrees < 0, degrees + 360.0, degrees);
}

}  // namespace

torch::Tensor LidarToEgoMatrix(const ModelConfig& config, const torch::Device& device) {
  const Quaternion q = {config.lidar_to_ego_rotation[0], config.lidar_to_ego_rotation[1],
                        config.lidar_to_ego_rotation[2], config.lidar_to_ego_rotation[3]};
  const Rotation3 r = RotationMatrix(q);
  torch::Tensor m = torch::eye(4, torch::kFloat64);
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) m[i][j] = r[i][j];
    m[i][3] = static_cast<double>(config.lidar_to_ego_translation[i]);
  }
  return m.to(device, torch::kFloat32);
}

torch::Tensor BevFormerCanBus(const torch::Tensor& can_bus, const torch::Tensor& cur_to_prev,
                              const torch::Tensor& has_prev) {
  const torch::Tensor can = can_bus.to(torch::kFloat64);
  const torch::Tensor motion = cur_to_prev.to(torch::kFloat64);
  const torch::Tensor history = has_prev.to(torch::kFloat64);
  const torch::Tensor r_cur = QuaternionMatrices(can.narrow(1, 3, 4));
  const torch::Tensor r_rel = motion.narrow(1, 0, 3).narrow(2, 0, 3);
  const torch::Tensor r_prev = r_cur.matmul(r_rel.transpose(1, 2));
  const torch::Tensor global_delta =
      r_prev.matmul(motion.narrow(1, 0, 3).select(2, 3).unsqueeze(-1)).squeeze(-1);  // [B, 3]
  const torch::Tensor yaw = can.select(1, 16);
  const torch::Tensor back = yaw - can.select(1, 17) * (kPi / 180.0);
  const torch::Tensor prev_yaw = torch::atan2(back.sin(), back.cos());
  torch::Tensor out = can.clone();
  out.narrow(1, 0, 3).copy_(global_delta * history.unsqueeze(-1));
  out.select(1, 16).copy_(PatchAngleDegrees(yaw) * (kPi / 180.0));
  out.select(1, 17).copy_((PatchAngleDegrees(yaw) - PatchAngleDegrees(prev_yaw)) * history);
  return out.to(torch::kFloat32);
}

BatchInput InGridFrame(const BatchInput& input, const ModelConfig& config) {
  BatchInput grid = input;
  if (config.can_bus_layout == CanBusLayout::kBevFormer)
    grid.can_bus = BevFormerCanBus(input.can_bus, input.cur_to_prev, input.has_prev);
  if (config.bev_frame == BevFrame::kLidar) {
    torch::Tensor lidar_to_ego = LidarToEgoMatrix(config, input.ego2img.device());
    grid.ego2img = input.ego2img.to(torch::kFloat32).matmul(lidar_to_ego);
    if (config.alignment == PrevBevAlignment::kBevFormer)
      lidar_to_ego.narrow(0, 0, 3).select(1, 3).zero_();
    const torch::Tensor ego_to_lidar = torch::linalg_inv(lidar_to_ego);
    grid.cur_to_prev = ego_to_lidar.matmul(input.cur_to_prev.to(torch::kFloat32)).matmul(lidar_to_ego);
  }
  return grid;
}

Detections DetectionsToEgo(const Detections& lidar, const ModelConfig& config) {
  const torch::Tensor m = LidarToEgoMatrix(config, lidar.boxes.device());
  const torch::Tensor r_t = m.narrow(0, 0, 3).narrow(1, 0, 3).t();  // row vectors: p R^T
  const torch::Tensor t = m.narrow(0, 0, 3).select(1, 3);
  const torch::Tensor& b = lidar.boxes;
  const torch::Tensor heading = -b.select(1, 6) - kPi / 2;
  const torch::Tensor zeros = torch::zeros_like(heading);
  const torch::Tensor direction = torch::stack({heading.cos(), heading.sin(), zeros}, 1).matmul(r_t);
  const torch::Tensor velocity = torch::stack({b.select(1, 7), b.select(1, 8), zeros}, 1).matmul(r_t);
  Detections ego = lidar;
  if (lidar.forecasts.defined()) ego.forecasts = GroundPointsToEgo(lidar.forecasts, config);
  ego.boxes = torch::cat({b.narrow(1, 0, 3).matmul(r_t) + t, b.narrow(1, 3, 3),
                          torch::atan2(direction.select(1, 1), direction.select(1, 0)).unsqueeze(1),
                          velocity.narrow(1, 0, 2)},
                         1);
  return ego;
}

torch::Tensor GroundPointsToEgo(const torch::Tensor& lidar_xy, const ModelConfig& config) {
  const torch::Tensor m = LidarToEgoMatrix(config, lidar_xy.device()).to(lidar_xy.scalar_type());
  const torch::Tensor r_t = m.narrow(0, 0, 2).narrow(1, 0, 2).t();  // the xy rows of R, transposed
  return lidar_xy.matmul(r_t) + m.narrow(0, 0, 2).select(1, 3);
}

}  // namespace mambabev
