// mmcv's FFN, the feed-forward block of BEVFormer's encoder and decoder layers.
#pragma once

#include <torch/torch.h>

#include <cstdint>

namespace mambabev {

// out = x + dropout(project(expand(x))), expand = [Linear(C, F), ReLU, Dropout], project =
// Linear(F, C), on [..., C]. Parameters are named as mmcv's nested Sequential: layers.0.0.* and
// layers.1.* (layers.2 is the dropout). Weights start at LibTorch's Linear init; with
// xavier_init the two weights are then redrawn Xavier-uniform (the DETR head's init_weights).
class FeedForwardImpl : public torch::nn::Module {
 public:
  FeedForwardImpl(int64_t embed_dims, int64_t ffn_dims, double dropout, bool xavier_init);
  torch::Tensor forward(const torch::Tensor& x);

 private:
  torch::nn::Sequential expand{nullptr};  // layers.0
  torch::nn::Linear project{nullptr};     // layers.1
  torch::nn::Dropout dropout_{nullptr};   // layers.2
};
TORCH_MODULE(FeedForward);

}  // namespace mambabev
