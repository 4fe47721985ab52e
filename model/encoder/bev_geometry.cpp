#include "model/encoder/bev_geometry.h"

#include "model/attention/ms_deform_attn.h"

namespace mambabev {

torch::Tensor BevCellCentres(const ModelConfig& config, const torch::Device& device) {
  const auto opts = torch::TensorOptions().dtype(torch::kFloat32).device(device);
  const torch::Tensor xs = config.pc_range[0] + (torch::arange(config.bev_w, opts) + 0.5) *
                                                    config.cell_size_x();
  const torch::Tensor ys = config.pc_range[1] + (torch::arange(config.bev_h, opts) + 0.5) *
                                                    config.cell_size_y();
  // Row iy, column ix -> query iy * W + ix.
  const torch::Tensor gx = xs.view({1, -1}).expand({config.bev_h, config.bev_w});
  const torch::Tensor gy = ys.view({-1, 1}).expand({config.bev_h, config.bev_w});
  return torch::stack({gx, gy}, -1).reshape({-1, 2});
}

torch::Tensor PillarAnchors(const ModelConfig& config, const torch::Device& device) {
  const auto opts = torch::TensorOptions().dtype(torch::kFloat32).device(device);
  const int64_t points = config.pillar_points;
  const float z_min = config.pc_range[2];
  const float z_span = config.pc_range[5] - config.pc_range[2];
  const torch::Tensor fractions =
      points == 1 ? torch::full({1}, 0.5f, opts) : torch::linspace(0.5, 7.5, points, opts) / 8.0;
  const torch::Tensor zs = z_min + fractions * z_span;  // [P]
  const torch::Tensor xy = BevCellCentres(config, device);  // [HW, 2]
  const int64_t hw = xy.size(0);
  return torch::cat({xy.unsqueeze(0).expand({points, hw, 2}),
                     zs.view({points, 1, 1}).expand({points, hw, 1})},
                    -1);
}

PillarProjection ProjectPillars(const torch::Tensor& anchors, const torch::Tensor& ego2img,
                                int64_t image_height, int64_t image_width) {
  const int64_t points = anchors.size(0);
  const int64_t hw = anchors.size(1);
  // Homogeneous anchors [P*HW, 4].
  const torch::Tensor homo =
      torch::cat({anchors.reshape({-1, 3}), torch::ones({points * hw, 1}, anchors.options())}, -1);
  // [B, Ncam, 4, P*HW] -> [B, Ncam, P*HW, 4]
  const torch::Tensor cam = torch::matmul(ego2img, homo.t()).transpose(-1, -2);
  const torch::Tensor depth = cam.select(-1, 2);
  const torch::Tensor valid_depth = depth > 1e-5;
  const torch::Tensor safe_depth = torch::clamp_min(depth, 1e-5).unsqueeze(-1);
  torch::Tensor uv = cam.narrow(-1, 0, 2) / safe_depth;
  const torch::Tensor scale =
      torch::tensor({static_cast<float>(image_width), static_cast<float>(image_height)},
                    uv.options());
  uv = uv / scale;
  const torch::Tensor inside = valid_depth & (uv.select(-1, 0) > 0) & (uv.select(-1, 0) < 1) &
                               (uv.select(-1, 1) > 0) & (uv.select(-1, 1) < 1);
  const int64_t batch = ego2img.size(0);
  const int64_t cams = ego2img.size(1);
  PillarProjection out;
  // [B, Ncam, P, HW, 2] -> [B, Ncam, HW, P, 2]
  out.uv = uv.view({batch, cams, points, hw, 2}).permute({0, 1, 3, 2, 4}).contiguous();
  out.hits = inside.view({batch, cams, points, hw}).any(2);
  return out;
}

torch::Tensor AlignPreviousBev(const torch::Tensor& prev_bev, const torch::Tensor& cur_to_prev,
                               const ModelConfig& config) {
  const int64_t batch = prev_bev.size(0);
  const int64_t channels = prev_bev.size(2);
  const int64_t h = config.bev_h;
  const int64_t w = config.bev_w;
  const torch::Tensor centres = BevCellCentres(config, prev_bev.device());  // [HW, 2]
  // p_prev = R_xy * p + t_xy (the 2-D part of the rigid transform; BEV cells carry no height).
  const torch::Tensor rot = cur_to_prev.to(torch::kFloat32).narrow(1, 0, 2).narrow(2, 0, 2);
  const torch::Tensor trans = cur_to_prev.to(torch::kFloat32).narrow(1, 0, 2).select(2, 3);
  const torch::Tensor p_prev =
      torch::matmul(centres.unsqueeze(0), rot.transpose(1, 2)) + trans.unsqueeze(1);  // [B, HW, 2]
  // Metric -> grid_sample coordinates (align_corners=false: -1 and 1 are the grid's outer edges).
  const float x_min = config.pc_range[0], x_span = config.pc_range[3] - config.pc_range[0];
  const float y_min = config.pc_range[1], y_span = config.pc_range[4] - config.pc_range[1];
  const torch::Tensor gx = (p_prev.select(-1, 0) - x_min) / x_span * 2.0 - 1.0;
  const torch::Tensor gy = (p_prev.select(-1, 1) - y_min) / y_span * 2.0 - 1.0;
  const torch::Tensor grid = torch::stack({gx, gy}, -1).view({batch, h, w, 2});
  const torch::Tensor image = prev_bev.transpose(1, 2).reshape({batch, channels, h, w});
  const torch::Tensor sampled = GridSampleBilinear(image, grid);
  // Bilinear sampling blends towards zero within half a cell of the edge; beyond the old grid the
  // result must be exactly zero.
  const torch::Tensor inside = (gx.abs() <= 1.0) & (gy.abs() <= 1.0);  // [B, HW]
  return sampled.flatten(2).transpose(1, 2) * inside.unsqueeze(-1).to(prev_bev.scalar_type());
}

}  // namespace mambabev
