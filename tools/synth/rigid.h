// A rigid transform as a 3x3 rotation matrix and a translation, for the renderer's and the
// generator's inner loops (quaternions are converted once). p' = R * p + t. Header-only.
#pragma once

#include <cmath>

#include "base/rotation.h"
#include "scene/geometry.h"

namespace mambabev {

struct Rigid {
  double r[3][3] = {{1.0, 0.0, 0.0}, {0.0, 1.0, 0.0}, {0.0, 0.0, 1.0}};
  Vec3 t{0.0, 0.0, 0.0};

  Vec3 Apply(const Vec3& p) const {
    return {r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + t[2]};
  }
  Vec3 RotateVector(const Vec3& v) const {
    return {r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
            r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
            r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2]};
  }
  Rigid Inverse() const {
    Rigid inv;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) inv.r[i][j] = r[j][i];
    const Vec3 rt = inv.RotateVector(t);
    inv.t = {-rt[0], -rt[1], -rt[2]};
    return inv;
  }

  // The pose's transform (child -> parent); the quaternion is normalised first.
  static Rigid FromPose(const Pose& pose) {
    const Rotation3 r = RotationMatrix(pose.rotation);
    Rigid m;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) m.r[i][j] = r[i][j];
    m.t = pose.translation;
    return m;
  }
  // A rotation by `yaw_rad` about +z followed by a translation to `t`.
  static Rigid FromYaw(const Vec3& t, double yaw_rad) {
    Rigid m;
    const double c = std::cos(yaw_rad), s = std::sin(yaw_rad);
    m.r[0][0] = c;
    m.r[0][1] = -s;
    m.r[1][0] = s;
    m.r[1][1] = c;
    m.t = t;
    return m;
  }
};

// a * b: apply b, then a.
inline Rigid Compose(const Rigid& a, const Rigid& b) {
  Rigid m;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      m.r[i][j] = a.r[i][0] * b.r[0][j] + a.r[i][1] * b.r[1][j] + a.r[i][2] * b.r[2][j];
  m.t = a.Apply(b.t);
  return m;
}

// An angle wrapped into (-pi, pi].
inline double WrapAngle(double a) {
  a = std::remainder(a, 2.0 * M_PI);
  return a <= -M_PI ? a + 2.0 * M_PI : a;
}

}  // namespace mambabev
