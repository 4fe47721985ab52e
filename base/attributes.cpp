#include "base/attributes.h"

namespace mambabev {

std::string DefaultAttributeName(const std::string& class_name, double speed_mps) {
  const bool moving = speed_mps > kMovingSpeedMps;
  if (class_name == "car" || class_name == "truck" || class_name == "trailer" ||
      class_name == "construction_vehicle") {
    return moving ? "vehicle.moving" : "vehicle.parked";
  }
  if (class_name == "bus") return moving ? "vehicle.moving" : "vehicle.stopped";
  if (class_name == "pedestrian") return moving ? "pedestrian.moving" : "pedestrian.standing";
  if (class_name == "bicycle" || class_name == "motorcycle") {
    return moving ? "cycle.with_rider" : "cycle.without_rider";
  }
  return "";
}

}  // namespace mambabev
