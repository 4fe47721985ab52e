// Flat-coloured polygon meshes of synthetic objects, in the object's box frame: x forward (along
// the box length), y left, z up, origin at the box centre (nuScenes box convention), metres.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "scene/geometry.h"

namespace mambabev {

struct Rgb {
  uint8_t r = 0, g = 0, b = 0;
  bool operator==(const Rgb& o) const { return r == o.r && g == o.g && b == o.b; }
};

// A planar convex face: 3 or 4 corners, counter-clockwise seen from outside (from the side
// `normal` points to). `color` is the unshaded albedo; the renderer applies the sun.
struct MeshFace {
  std::array<Vec3, 4> corners{};
  int num_corners = 4;
  Vec3 normal{0.0, 0.0, 1.0};  // unit, outward
  Rgb color;
};

struct Mesh {
  std::vector<MeshFace> faces;
};

}  // namespace mambabev
