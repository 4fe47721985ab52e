#include "train/detection_loss.h"

#include <gtest/gtest.h>

#include <cmath>

namespace mambabev {
namespace {

DetectionTargets OneTarget(int64_t label, const std::vector<float>& code) {
  DetectionTargets t;
  t.labels = torch::tensor({label}, torch::kInt64);
  t.codes = torch::tensor(code).reshape({1, 10});
  return t;
}

TEST(SigmoidFocalLossTest, MatchesHandComputedValues) {
  const torch::Tensor logits = torch::tensor({0.0, 0.0, 2.0, -1.0}, torch::kFloat64);
  const torch::Tensor targets = torch::tensor({1.0, 0.0, 1.0, 0.0}, torch::kFloat64);
  const torch::Tensor loss = SigmoidFocalLoss(logits, targets, 0.25, 2.0);
  // logit 0, t 1: BCE log 2, weight 0.25 * 0.5^2.
  EXPECT_NEAR(loss[0].item<double>(), std::log(2.0) * 0.25 * 0.25, 1e-12);
  // logit 0, t 0: BCE log 2, weight 0.75 * 0.5^2.
  EXPECT_NEAR(loss[1].item<double>(), std::log(2.0) * 0.75 * 0.25, 1e-12);
  // logit 2, t 1: p = 0.8807970779778823, BCE -log p, weight 0.25 (1 - p)^2.
  const double p = 0.8807970779778823;
  EXPECT_NEAR(loss[2].item<double>(), -std::log(p) * 0.25 * (1 - p) * (1 - p), 1e-12);
  // logit -1, t 0: p = 0.2689414213699951, BCE -log(1 - p), weight 0.75 p^2.
  const double q = 0.2689414213699951;
  EXPECT_NEAR(loss[3].item<double>(), -std::log(1 - q) * 0.75 * q * q, 1e-12);
}

// Two queries, one box of class 2 that query 1 matches (it predicts the box exactly apart from
// 1 m in x and 2 m/s in vx).
struct OneBoxFixture {
  torch::Tensor logits = torch::zeros({1, 2, 10}, torch::kFloat64);  // every probability 0.5
  torch::Tensor codes = torch::zeros({1, 2, 10}, torch::kFloat64);
  DetectionTargets target = OneTarget(2, {5.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f});
  OneBoxFixture() {
    codes[0][0] = torch::tensor({-40.0, 30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0}, torch::kFloat64);
    codes[0][1] = torch::tensor({6.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 0.0}, torch::kFloat64);
  }
};

TEST(LayerDetectionLossTest, MatchesHandComputedValues) {
  OneBoxFixture f;
  int64_t matched = 0;
  const LayerLoss loss = LayerDetectionLoss(f.logits, f.codes, {f.target}, {}, &matched);
  EXPECT_EQ(matched, 1);
  // 20 logits at 0: one positive (log 2 * 0.0625), 19 negatives (log 2 * 0.1875); weight 2, N 1.
  const double cls = 2.0 * (std::log(2.0) * 0.0625 + 19 * std::log(2.0) * 0.1875);
  EXPECT_NEAR(loss.cls.item<double>(), cls, 1e-12);
  // |6 - 5| * 1 + |2 - 0| * 0.2, weight 0.25, N 1.
  EXPECT_NEAR(loss.box.item<double>(), 0.25 * (1.0 + 0.4), 1e-12);
}

TEST(LayerDetectionLossTest, IsNormalisedByTheNumberOfGroundTruthBoxes) {
  OneBoxFixture f;
  const LayerLoss one = LayerDetectionLoss(f.logits, f.codes, {f.target}, {});
  // The same sample twice: twice the sums over twice the boxes.
  const LayerLoss two = LayerDetectionLoss(torch::cat({f.logits, f.logits}),
                                           torch::cat({f.codes, f.codes}), {f.target, f.target}, {});
  EXPECT_NEAR(two.cls.item<double>(), one.cls.item<double>(), 1e-12);
  EXPECT_NEAR(two.box.item<double>(), one.box.item<double>(), 1e-12);
  // A sample without boxes adds negatives to the sum but nothing to N.
  DetectionTargets none;
  none.labels = torch::zeros({0}, torch::kInt64);
  none.codes = torch::zeros({0, 10});
  const LayerLoss with_empty = LayerDetectionLoss(torch::cat({f.logits, f.logits}),
                                                  torch::cat({f.codes, f.codes}), {f.target, none}, {});
  EXPECT_NEAR(with_empty.cls.item<double>(), one.cls.item<double>() + 2.0 * 20 * std::log(2.0) * 0.1875,
              1e-12);
  EXPECT_NEAR(with_empty.box.item<double>(), one.box.item<double>(), 1e-12);
}

TEST(LayerDetectionLossTest, WithoutBoxesDividesByOne) {
  DetectionTargets none;
  none.labels = torch::zeros({0}, torch::kInt64);
  none.codes = torch::zeros({0, 10});
  const LayerLoss loss = LayerDetectionLoss(torch::zeros({1, 3, 10}), torch::zeros({1, 3, 10}), {none}, {});
  EXPECT_NEAR(loss.cls.item<double>(), 2.0 * 30 * std::log(2.0) * 0.1875, 1e-5);
  EXPECT_EQ(loss.box.item<double>(), 0.0);
}

TEST(ComputeDetectionLossTest, SumsEveryDecoderLayer) {
  OneBoxFixture f;
  torch::Tensor logits = torch::stack({f.logits, f.logits + 1.0});
  torch::Tensor codes = torch::stack({f.codes, f.codes});
  const DetectionLoss loss = ComputeDetectionLoss(logits, codes, {f.target}, {});
  ASSERT_EQ(loss.layers.size(), 2u);
  const LayerLoss l0 = LayerDetectionLoss(logits[0], codes[0], {f.target}, {});
  const LayerLoss l1 = LayerDetectionLoss(logits[1], codes[1], {f.target}, {});
  EXPECT_NEAR(loss.total.item<double>(),
              (l0.cls + l0.box + l1.cls + l1.box).item<double>(), 1e-12);
  EXPECT_NE(l0.cls.item<double>(), l1.cls.item<double>());
  EXPECT_EQ(loss.num_matched, 1);
}

TEST(ComputeDetectionLossTest, GradientsReachTheMatchedBoxOnly) {
  OneBoxFixture f;
  torch::Tensor codes = f.codes.unsqueeze(0).clone().requires_grad_(true);
  const DetectionLoss loss = ComputeDetectionLoss(f.logits.unsqueeze(0), codes, {f.target}, {});
  loss.total.backward();
  const torch::Tensor grad = codes.grad()[0][0];
  EXPECT_EQ(grad[0].abs().sum().item<double>(), 0.0);                 // query 0 unmatched
  EXPECT_NEAR(grad[1][0].item<double>(), 0.25, 1e-12);                 // d|6 - 5| * 0.25
  EXPECT_NEAR(grad[1][8].item<double>(), 0.25 * 0.2, 1e-12);           // vx, code weight 0.2
}

}  // namespace
}  // namespace mambabev
