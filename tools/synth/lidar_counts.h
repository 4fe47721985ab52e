// Point-count ground truth for synthetic frames (the devkit's num_lidar_pts / num_radar_pts,
// which its evaluation filters on): rays of a simulated spinning lidar on the ego roof, each
// counted for the box it hits first, with the ground and the other boxes occluding.
//
// Lidar: kLidarBeams beams from -30.67 to +10.67 degrees elevation (like nuScenes' 32-beam
// LIDAR_TOP), kLidarAzimuthSteps per revolution, mounted at kLidarPositionEgo, range
// kLidarRangeM. Radar is a proxy: objects with lidar hits get 1 + hits / 30 returns (at most 8),
// except pedestrians and traffic cones (weak reflectors), which get none.
#pragma once

#include <vector>

#include "scene/geometry.h"

namespace mambabev {

inline constexpr int kLidarBeams = 32;
inline constexpr int kLidarAzimuthSteps = 1024;
inline constexpr double kLidarRangeM = 70.0;
inline constexpr Vec3 kLidarPositionEgo = {0.94, 0.0, 1.84};

struct EgoBox {
  Vec3 center{};    // ego frame, m
  Vec3 size_wlh{};  // w along the box's y, l along its x
  double yaw = 0.0;
};

// Number of lidar rays whose first hit is each box (same order as `boxes`).
std::vector<int> CountLidarHits(const std::vector<EgoBox>& boxes);

// The radar proxy from the class index (DetectionClassNames order) and the lidar count.
int RadarPointsProxy(int class_index, int lidar_hits);

}  // namespace mambabev
