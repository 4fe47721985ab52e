#include "model/core/feed_forward.h"

namespace mambabev {

FeedForwardImpl::FeedForwardImpl(int64_t embed_dims, int64_t ffn_dims, double dropout,
                                 bool xavier_init) {
  torch::nn::Linear fc1(embed_dims, ffn_dims);
  torch::nn::Linear fc2(ffn_dims, embed_dims);
  if (xavier_init) {
    torch::NoGradGuard no_grad;
    torch::nn::init::xavier_uniform_(fc1->weight);
    torch::nn::init::xavier_uniform_(fc2->weight);
  }
  auto layers = register_module("layers", std::make_shared<torch::nn::Module>());
  expand = layers->register_module(
      "0", torch::nn::Sequential(fc1, torch::nn::ReLU(), torch::nn::Dropout(dropout)));
  project = layers->register_module("1", fc2);
  dropout_ = layers->register_module("2", torch::nn::Dropout(dropout));
}

torch::Tensor FeedForwardImpl::forward(const torch::Tensor& x) {
  return x + dropout_(project(expand->forward(x)));
}

}  // namespace mambabev
