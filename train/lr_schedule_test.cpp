#include "train/lr_schedule.h"

#include <gtest/gtest.h>

#include <cmath>

namespace mambabev {
namespace {

LrScheduleOptions Bevformer(int64_t total) {
  LrScheduleOptions o;  // base 2e-4, warm-up 500 at 1/3, min ratio 1e-3
  o.total_iters = total;
  return o;
}

TEST(LrScheduleTest, WarmUpStartsAtOneThirdOfTheCosine) {
  const LrScheduleOptions o = Bevformer(10000);
  EXPECT_NEAR(LearningRateAt(o, 0), 2e-4 / 3.0, 1e-15);
}

TEST(LrScheduleTest, WarmUpIsLinearInItsFactor) {
  const LrScheduleOptions o = Bevformer(10000);
  // Iteration 250: factor 1 - (1 - 0.5) * (2/3) = 2/3 of the cosine value there.
  const double min_lr = 2e-7;
  const double regular = min_lr + (2e-4 - min_lr) * (1 + std::cos(M_PI * 0.025)) / 2;
  EXPECT_NEAR(LearningRateAt(o, 250), regular * 2.0 / 3.0, 1e-15);
}

TEST(LrScheduleTest, EndOfWarmUpJoinsTheCosine) {
  const LrScheduleOptions o = Bevformer(10000);
  const double min_lr = 2e-7;
  const double at_500 = min_lr + (2e-4 - min_lr) * (1 + std::cos(M_PI * 0.05)) / 2;
  EXPECT_NEAR(LearningRateAt(o, 500), at_500, 1e-15);
  // Just before, still warming up: a little below.
  EXPECT_LT(LearningRateAt(o, 499), at_500);
  EXPECT_GT(LearningRateAt(o, 499), at_500 * 0.99);
}

TEST(LrScheduleTest, MidCosineIsHalfwayBetweenBaseAndMin) {
  const LrScheduleOptions o = Bevformer(10000);
  EXPECT_NEAR(LearningRateAt(o, 5000), (2e-4 + 2e-7) / 2, 1e-15);
}

TEST(LrScheduleTest, EndsAtMinLr) {
  const LrScheduleOptions o = Bevformer(10000);
  EXPECT_NEAR(LearningRateAt(o, 10000), 2e-7, 1e-18);
  EXPECT_GT(LearningRateAt(o, 9999), 2e-7);
}

TEST(LrScheduleTest, NoWarmUp) {
  LrScheduleOptions o = Bevformer(100);
  o.warmup_iters = 0;
  EXPECT_DOUBLE_EQ(LearningRateAt(o, 0), 2e-4);
}

TEST(LrScheduleTest, ProblemNamesTheField) {
  LrScheduleOptions o = Bevformer(0);
  EXPECT_EQ(o.Problem(), "total_iters must be positive; was 0");
  o.total_iters = 1;
  EXPECT_EQ(o.Problem(), "");
  o.warmup_ratio = 0.0;
  EXPECT_NE(o.Problem().find("warmup_ratio"), std::string::npos);
}

}  // namespace
}  // namespace mambabev
