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

torch::Tensor YawChangeDegrees(const torch::Tensor& cur_to_prev) {
  const torch::Tensor m = cur_to_prev.to(torch::kFloat32);
  return torch::atan2(m.select(1, 1).select(1, 0), m.select(1, 0).select(1, 0)) * (180.0 / M_PI);
}

torch::Tensor RotatePreviousBev(const torch::Tensor& prev_bev, const torch::Tensor& angle_deg,
                                const ModelConfig& config) {
  const int64_t batch = prev_bev.size(0), channels = prev_bev.size(2);
  const int64_t h = config.bev_h, w = config.bev_w;
  // The inverse affine matrix (output pixel -> source pixel, both relative to the image centre),
  // in double as torchvision computes it: rotation by -angle about the centre offset c.
  const double cx = config.rotate_center[0] - 0.5 * static_cast<double>(w);
  const double cy = config.rotate_center[1] - 0.5 * static_cast<double>(h);
  const torch::Tensor angles = angle_deg.to(torch::kCPU, torch::kDouble).contiguous();
  std::vector<float> theta;
  for (int64_t b = 0; b < batch; ++b) {
    const double rad = -angles[b].item<double>() * M_PI / 180.0;
    double m[6] = {std::cos(rad), std::sin(rad), 0.0, -std::sin(rad), std::cos(rad), 0.0};
    m[2] += m[0] * -cx + m[1] * -cy + cx;
    m[5] += m[3] * -cx + m[4] * -cy + cy;
    theta.insert(theta.end(), m, m + 6);
  }
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat32).device(prev_bev.device());
  const torch::Tensor thetas = torch::tensor(theta, f32).view({batch, 2, 3});
  // Pixel centres relative to the image centre, [HW, 3] = (x, y, 1) in query order.
  const torch::Tensor xs = torch::linspace(-0.5 * w + 0.5, 0.5 * w - 0.5, w, f32);
  const torch::Tensor ys = torch::linspace(-0.5 * h + 0.5, 0.5 * h - 0.5, h, f32);
  const torch::Tensor base = torch::stack({xs.view({1, w}).expand({h, w}), ys.view({h, 1}).expand({h, w}),
                                           torch::ones({h, w}, f32)},
                                          -1)
                                 .view({1, h * w, 3});
  const torch::Tensor half = torch::tensor({0.5f * static_cast<float>(w), 0.5f * static_cast<float>(h)}, f32);
  const torch::Tensor grid =
      base.expand({batch, h * w, 3}).bmm(thetas.transpose(1, 2) / half).view({batch, h, w, 2});
  const torch::Tensor image = prev_bev.transpose(1, 2).reshape({batch, channels, h, w});
  const auto dtype = image.scalar_type();
  const bool widen = image.is_cpu() && (dtype == torch::kHalf || dtype == torch::kBFloat16);
  namespace F = torch::nn::functional;
  const torch::Tensor rotated = F::grid_sample(
      widen ? image.to(torch::kFloat32) : image, widen ? grid : grid.to(dtype),
      F::GridSampleFuncOptions().mode(torch::kNearest).padding_mode(torch::kZeros).align_corners(false));
  return rotated.to(dtype).flatten(2).transpose(1, 2);
}

torch::Tensor BevFormerShift(const torch::Tensor& cur_to_prev, const ModelConfig& config) {
  const torch::Tensor m = cur_to_prev.to(torch::kFloat32);
  const torch::Tensor rot = m.narrow(1, 0, 3).narrow(2, 0, 3);     // [B, 3, 3]
  const torch::Tensor trans = m.narrow(1, 0, 3).select(2, 3);      // [B, 3]
  const torch::Tensor in_current = torch::matmul(rot.transpose(1, 2), trans.unsqueeze(-1)).squeeze(-1);
  const torch::Tensor extent =
      torch::tensor({config.pc_range[3] - config.pc_range[0], config.pc_range[4] - config.pc_range[1]},
                    in_current.options());
  return in_current.narrow(1, 0, 2) / extent;
}

torch::Tensor BevReferencePoints(const ModelConfig& config, const torch::Device& device) {
  const auto opts = torch::TensorOptions().dtype(torch::kFloat32).device(device);
  const int64_t h = config.bev_h, w = config.bev_w;
  const torch::Tensor xs = torch::linspace(0.5, w - 0.5, w, opts) / static_cast<double>(w);
  const torch::Tensor ys = torch::linspace(0.5, h - 0.5, h, opts) / static_cast<double>(h);
  return torch::stack({xs.view({1, w}).expand({h, w}), ys.view({h, 1}).expand({h, w})}, -1)
      .reshape({h * w, 2});
}

}  // namespace mambabev
