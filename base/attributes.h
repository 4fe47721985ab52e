// The nuScenes attribute conventions, shared by everything that names an attribute: the scene
// writers (converter, synthetic generator), the clients' submissions, the trainer's held-out
// scoring and the server's results. Depends on the standard library only, so any translation
// unit can include it (base/ is below model/, scene/ and server/).
#pragma once

#include <string>

namespace mambabev {

// Above this speed (m/s) an object is moving.
constexpr double kMovingSpeedMps = 0.2;

// The attribute the devkit's conventions assign from the class and speed (m/s): above
// kMovingSpeedMps vehicle.moving / pedestrian.moving / cycle.with_rider, otherwise
// vehicle.parked (bus: vehicle.stopped) / pedestrian.standing / cycle.without_rider; "" for
// barrier and traffic_cone (and for unknown classes).
std::string DefaultAttributeName(const std::string& class_name, double speed_mps);

}  // namespace mambabev
