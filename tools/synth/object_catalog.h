// What each of the 10 detection classes looks like in synthetic scenes: nominal size, colour,
// plausible speeds, and the mesh built inside a box of a given size. Class indices follow
// DetectionClassNames() (the devkit's order).
//
// Every mesh lies inside its box [-l/2, l/2] x [-w/2, w/2] x [-h/2, h/2] and touches all six of
// its planes, so the box is the tight bounding box of what is drawn. Vehicles, cycles and
// pedestrians show heading: their front (+x) faces are the albedo lightened towards white, their
// back (-x) faces darkened (headlights vs tail-lights).
#pragma once

#include <string>

#include "scene/geometry.h"
#include "tools/synth/mesh.h"

namespace mambabev {

enum SynthClass : int {
  kClassCar = 0,
  kClassTruck,
  kClassBus,
  kClassTrailer,
  kClassConstructionVehicle,
  kClassPedestrian,
  kClassMotorcycle,
  kClassBicycle,
  kClassTrafficCone,
  kClassBarrier,
};

struct ClassStyle {
  Vec3 size_wlh;         // nominal [w, l, h] (m); parked cycles are kParkedCycleHeight as tall
  Rgb color;             // main albedo; distinct per class
  double min_speed_mps;  // moving objects of the class drive within [min, max]; 0 0: static
  double max_speed_mps;
};

// Height of a cycle without a rider relative to one with a rider.
inline constexpr double kParkedCycleHeight = 0.72;

const ClassStyle& StyleOf(int class_index);

// Albedo of the front and back faces of heading-carrying parts.
Rgb FrontColor(const Rgb& albedo);
Rgb BackColor(const Rgb& albedo);

// The mesh of an object of `class_index` filling a box of `size_wlh`. `with_rider` adds a rider
// to motorcycles and bicycles (ignored for other classes); `brightness` (about 0.9 .. 1.1)
// scales the albedo of the class-coloured parts.
Mesh BuildObjectMesh(int class_index, const Vec3& size_wlh, bool with_rider, double brightness);

}  // namespace mambabev
