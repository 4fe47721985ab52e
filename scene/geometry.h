// Small rigid-body helpers shared by the scene tools and the evaluators.
//
// Conventions (as nuScenes): quaternions are [w, x, y, z] and act as active rotations; a pose
// maps its frame into the parent frame (p_parent = R * p + t). Yaw is the angle of the rotated
// x axis in the parent's xy plane, atan2(y, x), as the devkit's quaternion_yaw. Functions that
// rotate normalise the quaternion first (as pyquaternion does); callers validate unit norm.
#pragma once

#include <array>

#include "model/core/ego_motion.h"

namespace mambabev {

using Vec2 = std::array<double, 2>;
using Vec3 = std::array<double, 3>;
using Quat = std::array<double, 4>;  // w, x, y, z

// Largest accepted | |q| - 1 | for a quaternion read from a file (scene or predictions).
inline constexpr double kUnitQuaternionTolerance = 1e-3;

double Norm(const Quat& q);
Quat Normalized(const Quat& q);
Quat Conjugate(const Quat& q);
Quat Multiply(const Quat& a, const Quat& b);  // a * b: rotate by b, then by a
Vec3 Rotate(const Quat& q, const Vec3& v);
double QuaternionYaw(const Quat& q);
Quat YawToQuaternion(double yaw_rad);  // rotation about +z

// Pose (model/core/ego_motion.h, shared with the model so one type exists per name):
// p_parent = Rotate(rotation, p_child) + translation.
Vec3 TransformPoint(const Pose& pose, const Vec3& p_child);
Vec3 InverseTransformPoint(const Pose& pose, const Vec3& p_parent);

// True if `point` lies inside (or on the surface of) the box with centre `center`, size
// [w, l, h] (w along the box's y axis, l along x, h along z) and orientation `rotation`, all in
// the same frame: the devkit's points_in_box.
bool PointInBox(const Vec3& center, const Vec3& size_wlh, const Quat& rotation, const Vec3& point);

// Python's float modulo (result has the sign of `period`), as the devkit's angle_diff uses.
double PythonMod(double value, double period);

// The devkit's angle_diff: signed difference x - y modulo `period`, shifted into (-pi, pi].
double AngleDiff(double x_rad, double y_rad, double period_rad);

}  // namespace mambabev
