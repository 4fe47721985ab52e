// A small nuScenes release for tests, in the real layout (<dataroot>/<version>/<table>.json and
// <dataroot>/samples/CAM_*/...jpg), with values simple enough to check conversions by hand.
//
// Sensors: six cameras (16x9 images, CAM_FRONT K = [[1266.4, 0, 816.3], [0, 1266.4, 491.5],
// [0, 0, 1]], CAM_FRONT at (1.70, 0.00, 1.50) rotation [0.5, -0.5, 0.5, -0.5] in the ego frame),
// LIDAR_TOP at (0.94, 0, 1.84) yawed by -90 degrees (its x axis points right, as in nuScenes) and
// RADAR_FRONT. Every sample has one keyframe per sensor; cameras are read 0.02 s before the
// sample's timestamp, with the ego pose of that time. One CAM_FRONT sweep (not a keyframe, no
// image file) per scene must be ignored.
//
// scene-0001 (token "scene-a"): samples "a0".."a4", kFixtureT0Us + k * 0.5 s. The ego faces global
// +y (yaw 90 degrees) and drives at 4 m/s: at time t (s after a0) it is at (100, 200 + 4 t, 0).
//   car "inst-car" (vehicle.car, vehicle.moving, 12 lidar / 3 radar points) in a0..a4 at
//     x = 110, 111, 112.5, 113, 115, y = 210 + 0.5 k, z = 1, yaw 0 (global), size (2, 4.5, 1.6).
//   pedestrian "inst-ped" (human.pedestrian.adult, pedestrian.standing, 5 / 0) in a2 only, at
//     (101, 205, 0.9), yaw 0.
//   "inst-dog" (animal) in a1: dropped.
//   truck "inst-gap" (vehicle.truck, vehicle.parked) in a0 and a4 only (2 s apart): at (120, 200,
//     1.5) and (121, 204, 1.5).
//   bus "inst-bus" (vehicle.bus.rigid, vehicle.moving) in a0, a2, a4 at x = 130, 131, 134, y = 220.
//   bicycle rack "inst-rack" (static_object.bicycle_rack) in a1 at (105, 203, 0.5), size (1, 3,
//     1.2), yaw 0, and bicycle "inst-bike-rack" (vehicle.bicycle, cycle.without_rider) inside it at
//     (105, 203.2, 0.5).
// scene-0002 (token "scene-b"): samples "b0", "b1", kFixtureT0Us + 100 s + k * 0.5 s; the ego
//   faces global +x and drifts left: it is at (500 + 2 t, 600 + 4.4 t, 0). One instance of each
//   remaining class, in b0 and b1, 1 m further in x in b1 (vehicle.construction,
//   vehicle.trailer, vehicle.motorcycle, vehicle.bicycle, movable_object.trafficcone,
//   movable_object.barrier, human.pedestrian.child), and human.pedestrian.wheelchair (dropped).
// Annotation tokens are "ann-<instance without inst->-<sample>", e.g. "ann-car-a2".
#pragma once

#include <cstdint>
#include <map>
#include <string>

#include "absl/status/status.h"
#include "scene/json_cursor.h"

namespace mambabev {

inline constexpr int64_t kFixtureT0Us = 1533000000000000;

// The fixture's tables by name, each the JSON array its file holds.
std::map<std::string, Json> NuScenesFixtureTables();

// Writes `tables` as <dataroot>/<version>/<name>.json (every entry of the map) and a 16x9 JPEG
// for every keyframe camera sample_data's filename.
absl::Status WriteNuScenesFixture(const std::map<std::string, Json>& tables,
                                  const std::string& dataroot,
                                  const std::string& version = "v1.0-mini");

// The row of `table` whose "token" is `token` (a test mutates it); nullptr when absent.
Json* FixtureRow(std::map<std::string, Json>& tables, const std::string& table,
                 const std::string& token);

}  // namespace mambabev
