#include "base/attributes.h"

#include <gtest/gtest.h>

#include <array>
#include <string>
#include <vector>

namespace mambabev {
namespace {

TEST(DefaultAttributeNameTest, FollowsClassAndSpeedAsTheDevkit) {
  const std::vector<std::array<std::string, 3>> rules = {
      // class, at 0.2 m/s (not moving), at 0.21 m/s
      {"car", "vehicle.parked", "vehicle.moving"},
      {"truck", "vehicle.parked", "vehicle.moving"},
      {"trailer", "vehicle.parked", "vehicle.moving"},
      {"construction_vehicle", "vehicle.parked", "vehicle.moving"},
      {"bus", "vehicle.stopped", "vehicle.moving"},
      {"pedestrian", "pedestrian.standing", "pedestrian.moving"},
      {"bicycle", "cycle.without_rider", "cycle.with_rider"},
      {"motorcycle", "cycle.without_rider", "cycle.with_rider"},
      {"barrier", "", ""},
      {"traffic_cone", "", ""},
      {"unknown", "", ""},
  };
  for (const auto& [name, slow, fast] : rules) {
    EXPECT_EQ(DefaultAttributeName(name, 0.2), slow) << name;
    EXPECT_EQ(DefaultAttributeName(name, 0.21), fast) << name;
  }
}

}  // namespace
}  // namespace mambabev
