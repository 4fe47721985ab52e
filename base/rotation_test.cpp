#include "base/rotation.h"

#include <gtest/gtest.h>

#include <cmath>

namespace mambabev {
namespace {

std::array<double, 3> Apply(const Rotation3& r, const std::array<double, 3>& v) {
  return {r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
          r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
          r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2]};
}

TEST(RotationMatrixTest, IdentityQuaternionIsTheIdentity) {
  const Rotation3 r = RotationMatrix({1.0, 0.0, 0.0, 0.0});
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_EQ(r[i][j], i == j ? 1.0 : 0.0);
}

TEST(RotationMatrixTest, QuarterTurnsAboutEachAxisAreActive) {
  const double h = std::sqrt(0.5);
  // +90 degrees about z maps x to y; about x maps y to z; about y maps z to x.
  const auto xz = Apply(RotationMatrix({h, 0.0, 0.0, h}), {1.0, 0.0, 0.0});
  EXPECT_NEAR(xz[0], 0.0, 1e-12);
  EXPECT_NEAR(xz[1], 1.0, 1e-12);
  const auto yx = Apply(RotationMatrix({h, h, 0.0, 0.0}), {0.0, 1.0, 0.0});
  EXPECT_NEAR(yx[1], 0.0, 1e-12);
  EXPECT_NEAR(yx[2], 1.0, 1e-12);
  const auto zy = Apply(RotationMatrix({h, 0.0, h, 0.0}), {0.0, 0.0, 1.0});
  EXPECT_NEAR(zy[2], 0.0, 1e-12);
  EXPECT_NEAR(zy[0], 1.0, 1e-12);
}

TEST(RotationMatrixTest, NormalisesAndIsOrthonormal) {
  // A non-unit quaternion names the same rotation as its normalised self.
  const Rotation3 a = RotationMatrix({0.3, -1.2, 0.5, 2.0});
  const double n = std::sqrt(0.09 + 1.44 + 0.25 + 4.0);
  const Rotation3 b = RotationMatrix({0.3 / n, -1.2 / n, 0.5 / n, 2.0 / n});
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      EXPECT_NEAR(a[i][j], b[i][j], 1e-15);
      double dot = 0.0;  // R R^T = I
      for (int k = 0; k < 3; ++k) dot += a[i][k] * a[j][k];
      EXPECT_NEAR(dot, i == j ? 1.0 : 0.0, 1e-12);
    }
  }
  // det R = +1 (a rotation, not a reflection).
  const double det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1]) -
                     a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0]) +
                     a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
  EXPECT_NEAR(det, 1.0, 1e-12);
}

}  // namespace
}  // namespace mambabev
