// Geometry of the BEV grid: cell centres, pillar height anchors, projection of pillars into the
// cameras, and the alignment of the previous BEV map to the current ego pose (rigid, or
// BEVFormer's rotation and reference-point shift).
// Grid convention: see model/mambabev.h (query index iy * bev_w + ix; ix along ego x).
// All functions are pure; tensors are float32 on the device of their inputs.
#pragma once

#include <torch/torch.h>

#include "model/core/config.h"

namespace mambabev {

// Metric (x, y) of every cell centre in query order: [bev_h * bev_w, 2].
torch::Tensor BevCellCentres(const ModelConfig& config, const torch::Device& device);

// Metric 3-D anchors of every pillar: [pillar_points, bev_h * bev_w, 3]; anchor k sits at
// z_min + (0.5 + k * 7 / (P - 1)) / 8 * (z_max - z_min) (BEVFormer's linspace(0.5, 7.5, P) / 8).
torch::Tensor PillarAnchors(const ModelConfig& config, const torch::Device& device);

struct PillarProjection {
  torch::Tensor uv;    // [B, Ncam, HW, P, 2]: (u, v) normalised by the padded image size
  torch::Tensor hits;  // [B, Ncam, HW] bool: any anchor of the pillar lands inside the image
};

// Projects anchors [P, HW, 3] through ego2img [B, Ncam, 4, 4] (ego metres -> pixels). A point
// counts when its depth exceeds 1e-5 and 0 < u < 1, 0 < v < 1 after dividing by
// (image_width, image_height) of the padded input.
PillarProjection ProjectPillars(const torch::Tensor& anchors, const torch::Tensor& ego2img,
                                int64_t image_height, int64_t image_width);

// Resamples prev_bev [B, HW, C] onto the current grid: each current cell centre p is mapped by
// cur_to_prev [B, 4, 4] into the previous ego frame and the previous map is sampled there
// (bilinear); cells whose source lies outside the previous grid get zeros.
torch::Tensor AlignPreviousBev(const torch::Tensor& prev_bev, const torch::Tensor& cur_to_prev,
                               const ModelConfig& config);

// ---- BEVFormer's alignment (PerceptionTransformer.get_bev_features in BEVFormer) ------------
// The previous map is rotated by the yaw change about config.rotate_center, and the temporal
// self-attention samples it at each cell's reference point plus the ego translation. Together
// they map a static point exactly (up to the nearest-neighbour rounding), whatever the grid's
// axes, since both are taken from cur_to_prev in the grid's own frame.

// Yaw of the current ego frame relative to the previous one, degrees counter-clockwise (the
// rotation part of cur_to_prev [B, 4, 4] about z): [B] float32. BEVFormer's can_bus[-1].
torch::Tensor YawChangeDegrees(const torch::Tensor& cur_to_prev);

// torchvision's rotate(image, angle, center=rotate_center) on prev_bev [B, HW, C] seen as an
// image of bev_h rows and bev_w columns (row iy, column ix): nearest-neighbour, zeros where the
// source falls outside, angle_deg [B] counter-clockwise as displayed (row 0 on top). The
// inverse affine matrix and sampling grid are built as torchvision builds them (float32 grid,
// align_corners=false), so the nearest cells chosen are the same.
torch::Tensor RotatePreviousBev(const torch::Tensor& prev_bev, const torch::Tensor& angle_deg,
                                const ModelConfig& config);

// BEVFormer's `shift`: the ego translation since the previous frame, in the current frame, over
// the grid's extent: [B, 2] = (t_x / (x_max - x_min), t_y / (y_max - y_min)) with
// t = R^T * (translation of cur_to_prev), R its rotation. Float32.
torch::Tensor BevFormerShift(const torch::Tensor& cur_to_prev, const ModelConfig& config);

// The temporal self-attention's reference point of every cell in query order, normalised to
// [0, 1]: ((ix + 0.5) / bev_w, (iy + 0.5) / bev_h): [HW, 2] float32 (BEVFormer's ref_2d).
torch::Tensor BevReferencePoints(const ModelConfig& config, const torch::Device& device);

}  // namespace mambabev
