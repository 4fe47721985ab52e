#include "model/attention/ms_deform_attn.h"

namespace mambabev {

namespace F = torch::nn::functional;

torch::Tensor GridSampleBilinear(const torch::Tensor& input, const torch::Tensor& grid) {
  const auto options =
      F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false);
  const auto dtype = input.scalar_type();
  if (input.is_cpu() && (dtype == torch::kHalf || dtype == torch::kBFloat16)) {
    return F::grid_sample(input.to(torch::kFloat32), grid.to(torch::kFloat32), options).to(dtype);
  }
  return F::grid_sample(input, grid.to(dtype), options);
}

torch::Tensor MultiScaleDeformableSample(const torch::Tensor& value, const LevelShapes& shapes,
                                         const torch::Tensor& sampling_locations,
                                         const torch::Tensor& attention_weights) {
  const int64_t batch = value.size(0);
  const int64_t heads = value.size(2);
  const int64_t head_dim = value.size(3);
  const int64_t queries = sampling_locations.size(1);
  const int64_t points = sampling_locations.size(4);
  TORCH_CHECK(sampling_locations.size(3) == static_cast<int64_t>(shapes.size()),
              "sampling_locations has ", sampling_locations.size(3), " levels, shapes has ",
              shapes.size());

  // grid_sample wants coordinates in [-1, 1].
  const torch::Tensor grids = sampling_locations * 2.0 - 1.0;
  std::vector<torch::Tensor> sampled;
  sampled.reserve(shapes.size());
  int64_t start = 0;
  for (size_t level = 0; level < shapes.size(); ++level) {
    const auto [h, w] = shapes[level];
    // [B, HW, heads, dh] -> [B*heads, dh, H, W]
    torch::Tensor v = value.narrow(1, start, h * w)
                          .permute({0, 2, 3, 1})
                          .reshape({batch * heads, head_dim, h, w});
    // [B, Q, heads, P, 2] -> [B*heads, Q, P, 2]
    torch::Tensor g = grids.select(3, static_cast<int64_t>(level))
                          .permute({0, 2, 1, 3, 4})
                          .reshape({batch * heads, queries, points, 2});
    sampled.push_back(GridSampleBilinear(v, g));  // [B*heads, dh, Q, P]
    start += h * w;
  }
  // [B*heads, dh, Q, levels*P]
  torch::Tensor stacked = torch::stack(sampled, -2).flatten(-2);
  torch::Tensor weights = attention_weights.permute({0, 2, 1, 3, 4})
                              .reshape({batch * heads, 1, queries, -1})
                              .to(value.scalar_type());
  torch::Tensor out = (stacked * weights).sum(-1);  // [B*heads, dh, Q]
  return out.view({batch, heads * head_dim, queries}).transpose(1, 2).contiguous();
}

}  // namespace mambabev
