#include "base/rng.h"

#include <gtest/gtest.h>

#include <cstdint>

namespace mambabev {
namespace {

TEST(RngTest, SameSeedSameSequenceAndRanges) {
  Rng a(42), b(42), c(43);
  bool differs = false;
  for (int i = 0; i < 1000; ++i) {
    const double x = a.Uniform(-2.0, 3.0);
    EXPECT_EQ(x, b.Uniform(-2.0, 3.0));
    EXPECT_GE(x, -2.0);
    EXPECT_LT(x, 3.0);
    const int64_t k = a.UniformInt(3, 5);
    EXPECT_EQ(k, b.UniformInt(3, 5));
    EXPECT_GE(k, 3);
    EXPECT_LE(k, 5);
    differs |= c.Uniform01() != a.Uniform01();
    b.Uniform01();
  }
  EXPECT_TRUE(differs);
  // std::mt19937_64's 10000th output is fixed by the standard; Uniform01 keeps its top 53 bits.
  Rng d(5489);
  for (int i = 0; i < 9999; ++i) d.NextU64();
  EXPECT_EQ(d.NextU64(), 9981545732273789042ULL);
}

TEST(RngTest, WeightedFollowsWeightsAndSkipsZeros) {
  Rng rng(1);
  int counts[3] = {0, 0, 0};
  for (int i = 0; i < 20000; ++i) ++counts[rng.Weighted({1.0, 0.0, 3.0})];
  EXPECT_EQ(counts[1], 0);
  EXPECT_NEAR(counts[2] / 20000.0, 0.75, 0.02);
}

}  // namespace
}  // namespace mambabev
