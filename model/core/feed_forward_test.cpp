#include "model/core/feed_forward.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

namespace mambabev {
namespace {

constexpr int64_t kEmbed = 8, kFfn = 16;

TEST(FeedForwardTest, ParametersCarryMmcvNamesAndShapes) {
  FeedForward ffn(kEmbed, kFfn, 0.1, /*xavier_init=*/false);
  const auto params = ffn->named_parameters();
  std::vector<std::string> names;
  for (const auto& p : params) names.push_back(p.key());
  EXPECT_EQ(names, (std::vector<std::string>{"layers.0.0.weight", "layers.0.0.bias",
                                             "layers.1.weight", "layers.1.bias"}));
  EXPECT_EQ(params["layers.0.0.weight"].sizes(), (c10::IntArrayRef{kFfn, kEmbed}));
  EXPECT_EQ(params["layers.1.weight"].sizes(), (c10::IntArrayRef{kEmbed, kFfn}));
}

TEST(FeedForwardTest, AddsTheTwoLayerProjectionToItsInput) {
  FeedForward ffn(kEmbed, kFfn, 0.5, /*xavier_init=*/true);
  ffn->eval();  // dropout off
  const auto params = ffn->named_parameters();
  const torch::Tensor x = torch::randn({2, 3, kEmbed});
  const torch::Tensor hidden =
      torch::relu(torch::matmul(x, params["layers.0.0.weight"].t()) + params["layers.0.0.bias"]);
  const torch::Tensor expected =
      x + torch::matmul(hidden, params["layers.1.weight"].t()) + params["layers.1.bias"];
  torch::NoGradGuard no_grad;
  EXPECT_TRUE(torch::allclose(ffn->forward(x), expected, 1e-6, 1e-6));
}

// Without xavier_init the weights are LibTorch's Linear init, drawn in the order the layers are
// built (what the encoder's checkpoints were trained from); with it they are redrawn within
// the Xavier-uniform bound sqrt(6 / (fan_in + fan_out)), wider than Linear's 1 / sqrt(fan_in)
// for the second layer.
TEST(FeedForwardTest, InitIsLinearsDefaultOrXavierUniform) {
  torch::manual_seed(7);
  FeedForward plain(kEmbed, kFfn, 0.0, /*xavier_init=*/false);
  torch::manual_seed(7);
  torch::nn::Linear fc1(kEmbed, kFfn), fc2(kFfn, kEmbed);
  EXPECT_TRUE(torch::equal(plain->named_parameters()["layers.0.0.weight"], fc1->weight));
  EXPECT_TRUE(torch::equal(plain->named_parameters()["layers.1.weight"], fc2->weight));

  FeedForward xavier(kEmbed, kFfn, 0.0, /*xavier_init=*/true);
  const torch::Tensor w2 = xavier->named_parameters()["layers.1.weight"];
  const double xavier_bound = std::sqrt(6.0 / (kEmbed + kFfn));
  EXPECT_LE(w2.abs().max().item<double>(), xavier_bound);
  EXPECT_GT(w2.abs().max().item<double>(), 1.0 / std::sqrt(static_cast<double>(kFfn)));
}

}  // namespace
}  // namespace mambabev
