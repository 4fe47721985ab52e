// Unit quaternion -> rotation matrix: the one conversion every layer uses (the model's pose
// matrices, the scene library's point rotation, the renderer's rigid transforms).
//
// Conventions (as nuScenes and pyquaternion): q = [w, x, y, z] acts as an active rotation,
// p' = R * p. The quaternion is normalised first, so any non-zero q names a rotation; a caller
// that must refuse non-unit input validates it before calling. Standard library only.
#pragma once

#include <array>

namespace mambabev {

using Quaternion = std::array<double, 4>;                    // w, x, y, z
using Rotation3 = std::array<std::array<double, 3>, 3>;      // row-major, R[row][col]

// The rotation matrix of `q` after normalising it. Requires a non-zero q.
Rotation3 RotationMatrix(const Quaternion& q);

}  // namespace mambabev
