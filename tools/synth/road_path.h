// The road the synthetic scene is built on: a centreline in the global xy plane parametrised by
// arc length s (metres), sampled every kRoadSampleM. Positions off the centreline are road
// coordinates (s, d): d is the signed lateral offset, positive to the left of the direction of
// increasing s. Lanes, markings and object tracks are all given in road coordinates.
// Immutable after construction; thread-compatible.
#pragma once

#include <vector>

#include "scene/geometry.h"

namespace mambabev {

class Rng;

inline constexpr double kRoadSampleM = 0.5;

struct RoadPoint {
  double x = 0.0;  // global frame, m
  double y = 0.0;
  double heading_rad = 0.0;      // direction of increasing s, counter-clockwise from global x
  double curvature_per_m = 0.0;  // positive: turning left
};

// Curvature given at knots and linear in s between them (constant before the first and after
// the last knot): straight lines, arcs and clothoid transitions.
struct CurvatureKnot {
  double s_m = 0.0;
  double curvature_per_m = 0.0;
};

class RoadPath {
 public:
  // The centreline over [s_min_m, s_max_m] (s_min_m <= 0 <= s_max_m) passing through `origin`
  // with heading `heading_rad` at s = 0.
  RoadPath(double s_min_m, double s_max_m, const Vec2& origin, double heading_rad,
           std::vector<CurvatureKnot> knots);

  // A random drivable road: straight for s < 0, then from s = 0 a sequence of straights
  // (20-70 m) and curves (radius 45-120 m, 20-80 degrees, 12 m clothoid transitions) whose
  // heading stays within 75 degrees of the initial heading, so the road never folds back on
  // itself.
  static RoadPath Random(Rng& rng, double s_min_m, double s_max_m, const Vec2& origin,
                         double heading_rad);

  double s_min_m() const { return s_min_m_; }
  double s_max_m() const { return s_min_m_ + kRoadSampleM * (samples_.size() - 1); }
  const std::vector<CurvatureKnot>& knots() const { return knots_; }

  // The centreline at arc length s, interpolated between samples; beyond either end the road
  // continues straight.
  RoadPoint At(double s_m) const;
  // The global xy position of road coordinates (s, d).
  Vec2 Position(double s_m, double d_m) const;

  struct Coord {
    double s_m;
    double d_m;
  };
  // Road coordinates of a global xy point: projection onto the sampled centreline, searched
  // from the segment `*hint` (updated; start with any index) so that neighbouring queries are
  // O(1). For points well within the road's radius of curvature d is exact to millimetres and
  // s to about |d| * curvature * kRoadSampleM (the texture's dash phase, nothing else).
  Coord Project(double x, double y, int* hint) const;

 private:
  double CurvatureAt(double s_m) const;

  double s_min_m_;
  std::vector<CurvatureKnot> knots_;
  std::vector<RoadPoint> samples_;  // at s_min_m_ + i * kRoadSampleM
};

}  // namespace mambabev
