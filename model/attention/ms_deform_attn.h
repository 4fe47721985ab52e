// Multi-scale deformable attention sampling (Deformable DETR), pure tensor reference: one
// grid_sample per feature level, bilinear, align_corners=false, zeros outside the map.
// Differentiable; device and dtype follow the inputs.
#pragma once

#include <torch/torch.h>

#include <utility>
#include <vector>

namespace mambabev {

// Spatial size (height, width) of each feature level, in the order the levels are concatenated.
using LevelShapes = std::vector<std::pair<int64_t, int64_t>>;

// F::grid_sample(input, grid) bilinear, zeros padding, align_corners=false, in input's dtype
// (grid is cast to it). Where this LibTorch has no CPU kernel for that dtype (float16,
// bfloat16) it samples in float32 and rounds the result back.
torch::Tensor GridSampleBilinear(const torch::Tensor& input, const torch::Tensor& grid);

// value:              [B, S, heads, head_dim], S = sum of H_l * W_l, levels concatenated row-major.
// sampling_locations: [B, Q, heads, levels, points, 2], normalised (x, y) in [0, 1] per level.
// attention_weights:  [B, Q, heads, levels, points], already normalised (softmax) by the caller.
// Returns             [B, Q, heads * head_dim].
torch::Tensor MultiScaleDeformableSample(const torch::Tensor& value, const LevelShapes& shapes,
                                         const torch::Tensor& sampling_locations,
                                         const torch::Tensor& attention_weights);

}  // namespace mambabev
