#include "model/core/ego_motion.h"

#include <cmath>

#include "base/rotation.h"

namespace mambabev {

Mat4 Identity4() {
  Mat4 m{};
  for (int i = 0; i < 4; ++i) m[i][i] = 1.0;
  return m;
}

Mat4 PoseMatrix(const Pose& pose) {
  const Rotation3 r = RotationMatrix(pose.rotation);
  Mat4 m = Identity4();
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) m[i][j] = r[i][j];
    m[i][3] = pose.translation[i];
  }
  return m;
}

Mat4 Multiply(const Mat4& a, const Mat4& b) {
  Mat4 out{};
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j)
      for (int k = 0; k < 4; ++k) out[i][j] += a[i][k] * b[k][j];
  return out;
}

Mat4 RigidInverse(const Mat4& m) {
  Mat4 inv = Identity4();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) inv[i][j] = m[j][i];
  for (int i = 0; i < 3; ++i) {
    inv[i][3] = 0.0;
    for (int j = 0; j < 3; ++j) inv[i][3] -= inv[i][j] * m[j][3];
  }
  return inv;
}

Mat4 CurrentToPrevious(const Pose& previous, const Pose& current) {
  return Multiply(RigidInverse(PoseMatrix(previous)), PoseMatrix(current));
}

double YawOf(const Pose& pose) {
  const Mat4 m = PoseMatrix(pose);
  return std::atan2(m[1][0], m[0][0]);
}

std::array<float, 18> CanBusVector(const Pose& current, const Pose* previous,
                                   const CanSignals& signals) {
  constexpr double kPi = 3.14159265358979323846;
  std::array<float, 18> can{};
  const double yaw = YawOf(current);
  if (previous != nullptr) {
    const Mat4 rel = CurrentToPrevious(*previous, current);
    for (int i = 0; i < 3; ++i) can[i] = static_cast<float>(rel[i][3]);
    double dyaw = yaw - YawOf(*previous);
    dyaw = std::remainder(dyaw, 2.0 * kPi);
    can[17] = static_cast<float>(dyaw * 180.0 / kPi);
  }
  for (int i = 0; i < 4; ++i) can[3 + i] = static_cast<float>(current.rotation[i]);
  for (int i = 0; i < 3; ++i) {
    can[7 + i] = static_cast<float>(signals.acceleration_mps2[i]);
    can[10 + i] = static_cast<float>(signals.rotation_rate_radps[i]);
    can[13 + i] = static_cast<float>(signals.velocity_mps[i]);
  }
  can[16] = static_cast<float>(yaw);
  return can;
}

}  // namespace mambabev
