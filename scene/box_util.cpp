#include "scene/box_util.h"

#include <cmath>

namespace mambabev {

GroundTruthBox BoxFromEgo(const Pose& ego_pose, const Vec3& center_ego, const Vec3& size_wlh,
                          double yaw_ego, const Vec2& velocity_ego) {
  GroundTruthBox b;
  b.center_ego = center_ego;
  b.center_global = TransformPoint(ego_pose, center_ego);
  b.size_wlh = size_wlh;
  b.yaw_ego = yaw_ego;
  b.rotation_global = Normalized(Multiply(ego_pose.rotation, YawToQuaternion(yaw_ego)));
  b.velocity_ego = velocity_ego;
  if (std::isnan(velocity_ego[0]) || std::isnan(velocity_ego[1])) {
    b.velocity_ego = {std::nan(""), std::nan("")};
    b.velocity_global = b.velocity_ego;
  } else {
    // nuScenes' convention: velocity_ego = xy of R^-1 * [vx_global, vy_global, 0]. Invert that
    // 2x2 map (a rotation when the ego pose has no pitch or roll).
    const Quat inv = Conjugate(ego_pose.rotation);
    const Vec3 ex = Rotate(inv, {1.0, 0.0, 0.0}), ey = Rotate(inv, {0.0, 1.0, 0.0});
    const double det = ex[0] * ey[1] - ey[0] * ex[1];
    b.velocity_global = {(velocity_ego[0] * ey[1] - ey[0] * velocity_ego[1]) / det,
                         (ex[0] * velocity_ego[1] - velocity_ego[0] * ex[1]) / det};
  }
  return b;
}

}  // namespace mambabev
