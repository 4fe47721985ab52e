#include "scene/geometry.h"

#include <cmath>

#include "base/rotation.h"

namespace mambabev {

double Norm(const Quat& q) {
  return std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
}

Quat Normalized(const Quat& q) {
  const double n = Norm(q);
  return {q[0] / n, q[1] / n, q[2] / n, q[3] / n};
}

Quat Conjugate(const Quat& q) { return {q[0], -q[1], -q[2], -q[3]}; }

Quat Multiply(const Quat& a, const Quat& b) {
  return {a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
          a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
          a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
          a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]};
}

Vec3 Rotate(const Quat& q, const Vec3& v) {
  const Rotation3 r = RotationMatrix(q);
  return {r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
          r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
          r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2]};
}

double QuaternionYaw(const Quat& q) {
  const Vec3 v = Rotate(q, {1.0, 0.0, 0.0});
  return std::atan2(v[1], v[0]);
}

Quat YawToQuaternion(double yaw_rad) {
  return {std::cos(yaw_rad / 2), 0.0, 0.0, std::sin(yaw_rad / 2)};
}

Vec3 TransformPoint(const Pose& pose, const Vec3& p_child) {
  const Vec3 r = Rotate(pose.rotation, p_child);
  return {r[0] + pose.translation[0], r[1] + pose.translation[1], r[2] + pose.translation[2]};
}

Vec3 InverseTransformPoint(const Pose& pose, const Vec3& p_parent) {
  const Vec3 d = {p_parent[0] - pose.translation[0], p_parent[1] - pose.translation[1],
                  p_parent[2] - pose.translation[2]};
  return Rotate(Conjugate(pose.rotation), d);
}

bool PointInBox(const Vec3& center, const Vec3& size_wlh, const Quat& rotation, const Vec3& point) {
  const Vec3 local = InverseTransformPoint(Pose{center, rotation}, point);
  return std::fabs(local[0]) <= size_wlh[1] / 2 && std::fabs(local[1]) <= size_wlh[0] / 2 &&
         std::fabs(local[2]) <= size_wlh[2] / 2;
}

double PythonMod(double value, double period) {
  double r = std::fmod(value, period);
  if (r != 0.0 && ((r < 0.0) != (period < 0.0))) r += period;
  return r;
}

double AngleDiff(double x_rad, double y_rad, double period_rad) {
  double diff = PythonMod(x_rad - y_rad + period_rad / 2, period_rad) - period_rad / 2;
  if (diff > M_PI) diff -= 2 * M_PI;
  return diff;
}

}  // namespace mambabev
