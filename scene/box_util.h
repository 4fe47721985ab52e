// Helpers for writers of scenes and submissions (converters, the synthetic generator, clients),
// so that derived fields are computed one way everywhere.
#pragma once

#include <string>

#include "scene/geometry.h"
#include "scene/scene.h"

namespace mambabev {

// A ground-truth box given in the ego frame of a frame with pose `ego_pose` (ego -> global):
// fills center_ego / yaw_ego / velocity_ego as given and derives center_global,
// rotation_global (ego rotation * yaw about z) and velocity_global (the global xy velocity whose
// ego-frame xy, R^-1 * [vx, vy, 0] as nuScenes tooling rotates it, is velocity_ego; NaN stays
// NaN), so ValidateScene's consistency checks hold.
// class_name, attribute, instance id, point counts and future are left for the caller.
GroundTruthBox BoxFromEgo(const Pose& ego_pose, const Vec3& center_ego, const Vec3& size_wlh,
                          double yaw_ego, const Vec2& velocity_ego);

}  // namespace mambabev
