#include "train/hungarian_matcher.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <random>
#include <set>

namespace mambabev {
namespace {

DetectionTargets Targets(std::vector<int64_t> labels, const std::vector<std::vector<float>>& codes) {
  DetectionTargets t;
  t.labels = torch::tensor(labels, torch::kInt64);
  t.codes = torch::empty({static_cast<int64_t>(codes.size()), 10});
  for (size_t g = 0; g < codes.size(); ++g) t.codes[static_cast<int64_t>(g)] = torch::tensor(codes[g]);
  return t;
}

// FocalLossCost of one probability, written out from its definition.
double FocalCost(double p) {
  const double pos = -std::log(p + 1e-12) * 0.25 * (1 - p) * (1 - p);
  const double neg = -std::log(1 - p + 1e-12) * 0.75 * p * p;
  return pos - neg;
}

std::vector<int64_t> Values(const torch::Tensor& t) {
  const torch::Tensor c = t.contiguous();
  return std::vector<int64_t>(c.data_ptr<int64_t>(), c.data_ptr<int64_t>() + c.numel());
}

double Sigmoid(double x) { return 1.0 / (1.0 + std::exp(-x)); }

TEST(MatchingCostTest, TwoQueriesTwoBoxesMatchHandComputedValues) {
  torch::Tensor logits = torch::full({2, 10}, -5.0f);
  logits[0][3] = 1.0f;   // query 0 believes in class 3
  logits[1][7] = -1.0f;  // query 1 weakly in class 7
  torch::Tensor codes = torch::zeros({2, 10});
  codes[0] = torch::tensor({1.0f, 2.0f, 0.5f, 1.5f, -1.0f, 0.4f, 0.0f, 1.0f, 9.0f, 9.0f});
  codes[1] = torch::tensor({-3.0f, 4.0f, 0.0f, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f, -9.0f, 9.0f});
  const DetectionTargets targets =
      Targets({3, 7}, {{1.5f, 2.0f, 0.5f, 1.0f, -1.0f, 0.4f, 0.0f, 1.0f, 0.0f, 0.0f},
                       {-3.0f, 3.0f, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f}});
  const torch::Tensor cost = MatchingCost(logits, codes, targets, MatchCostOptions{});
  ASSERT_EQ(cost.scalar_type(), torch::kFloat64);
  ASSERT_EQ(cost.sizes(), (std::vector<int64_t>{2, 2}));
  // L1 over the first 8 entries (velocity ignored), by hand.
  const double l1[2][2] = {{0.5 + 0.5, 4 + 1 + 0.5 + 1.5 + 1 + 0.4},
                           {4.5 + 2 + 0.5 + 1 + 1 + 0.4 + 1 + 1, 1 + 1 + 1}};
  const double p[2][2] = {{Sigmoid(1.0), Sigmoid(-5.0)}, {Sigmoid(-5.0), Sigmoid(-1.0)}};
  for (int q = 0; q < 2; ++q) {
    for (int g = 0; g < 2; ++g) {
      const double expected = 2.0 * FocalCost(p[q][g]) + 0.25 * l1[q][g];
      EXPECT_NEAR(cost[q][g].item<double>(), expected, 1e-6) << "q=" << q << " g=" << g;
    }
  }
  const Assignment a = HungarianMatch(logits, codes, targets, MatchCostOptions{});
  EXPECT_EQ(Values(a.query_index), (std::vector<int64_t>{0, 1}));
  EXPECT_EQ(Values(a.target_index), (std::vector<int64_t>{0, 1}));
}

TEST(MatchingCostTest, VelocityDoesNotChangeTheCost) {
  torch::manual_seed(3);
  const torch::Tensor logits = torch::randn({4, 10});
  torch::Tensor codes = torch::randn({4, 10});
  const DetectionTargets targets = Targets({0, 9}, {std::vector<float>(10, 0.5f), std::vector<float>(10, -1.0f)});
  const torch::Tensor before = MatchingCost(logits, codes, targets, MatchCostOptions{});
  codes.narrow(1, 8, 2).fill_(100.0f);
  EXPECT_TRUE(torch::equal(before, MatchingCost(logits, codes, targets, MatchCostOptions{})));
}

TEST(MatchingCostTest, NonFiniteCostsBecomeHundred) {
  torch::Tensor codes = torch::zeros({1, 10});
  codes[0][0] = std::numeric_limits<float>::quiet_NaN();
  const DetectionTargets targets = Targets({0}, {std::vector<float>(10, 0.0f)});
  const torch::Tensor cost = MatchingCost(torch::zeros({1, 10}), codes, targets, MatchCostOptions{});
  EXPECT_EQ(cost[0][0].item<double>(), 100.0);
}

double TotalCost(const torch::Tensor& cost, const Assignment& a) {
  double total = 0.0;
  for (int64_t i = 0; i < a.query_index.numel(); ++i)
    total += cost[a.query_index[i].item<int64_t>()][a.target_index[i].item<int64_t>()].item<double>();
  return total;
}

// Minimum over every way of giving each box its own query (G <= Q) or each query its own box.
double BruteForceMin(const torch::Tensor& cost) {
  const int64_t q = cost.size(0), g = cost.size(1);
  const int64_t small = std::min(q, g), big = std::max(q, g);
  std::vector<int64_t> perm(static_cast<size_t>(big));
  std::iota(perm.begin(), perm.end(), 0);
  double best = std::numeric_limits<double>::infinity();
  do {
    double total = 0.0;
    for (int64_t i = 0; i < small; ++i) {
      const int64_t other = perm[static_cast<size_t>(i)];
      total += q <= g ? cost[i][other].item<double>() : cost[other][i].item<double>();
    }
    best = std::min(best, total);
  } while (std::next_permutation(perm.begin(), perm.end()));
  return best;
}

TEST(HungarianMatchTest, AssignmentCostEqualsBruteForceMinimum) {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 40; ++trial) {
    const int64_t q = 1 + static_cast<int64_t>(rng() % 6), g = 1 + static_cast<int64_t>(rng() % 6);
    torch::manual_seed(static_cast<uint64_t>(trial));
    const torch::Tensor logits = torch::randn({q, 10}) * 3;
    const torch::Tensor codes = torch::randn({q, 10}) * 5;
    std::vector<int64_t> labels;
    std::vector<std::vector<float>> target_codes;
    for (int64_t i = 0; i < g; ++i) {
      labels.push_back(static_cast<int64_t>(rng() % 10));
      const torch::Tensor c = torch::randn({10}) * 5;
      target_codes.emplace_back(c.data_ptr<float>(), c.data_ptr<float>() + 10);
    }
    const DetectionTargets targets = Targets(labels, target_codes);
    const Assignment a = HungarianMatch(logits, codes, targets, MatchCostOptions{});
    ASSERT_EQ(a.query_index.numel(), std::min(q, g));
    const std::vector<int64_t> queries = Values(a.query_index), gts = Values(a.target_index);
    EXPECT_EQ(std::set<int64_t>(queries.begin(), queries.end()).size(), queries.size()) << trial;
    EXPECT_EQ(std::set<int64_t>(gts.begin(), gts.end()).size(), gts.size()) << trial;
    const torch::Tensor cost = MatchingCost(logits, codes, targets, MatchCostOptions{});
    EXPECT_NEAR(TotalCost(cost, a), BruteForceMin(cost), 1e-9) << "trial " << trial;
  }
}

TEST(HungarianMatchTest, NoTargetsGiveNoPairs) {
  DetectionTargets none;
  none.labels = torch::zeros({0}, torch::kInt64);
  none.codes = torch::zeros({0, 10});
  const Assignment a = HungarianMatch(torch::zeros({5, 10}), torch::zeros({5, 10}), none, {});
  EXPECT_EQ(a.query_index.numel(), 0);
  EXPECT_EQ(a.target_index.numel(), 0);
}

}  // namespace
}  // namespace mambabev
