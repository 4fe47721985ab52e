#include "tools/synth/road_path.h"

#include <algorithm>
#include <cmath>

#include "base/rng.h"

namespace mambabev {

namespace {

constexpr double kTransitionM = 12.0;
constexpr double kMaxHeadingDeviationRad = 75.0 * M_PI / 180.0;

}  // namespace

RoadPath::RoadPath(double s_min_m, double s_max_m, const Vec2& origin, double heading_rad,
                   std::vector<CurvatureKnot> knots)
    : knots_(std::move(knots)) {
  const int back = static_cast<int>(std::ceil(std::max(0.0, -s_min_m) / kRoadSampleM));
  const int fwd = static_cast<int>(std::ceil(std::max(0.0, s_max_m) / kRoadSampleM));
  s_min_m_ = -back * kRoadSampleM;
  samples_.resize(back + fwd + 1);
  for (size_t i = 0; i < samples_.size(); ++i) {
    samples_[i].curvature_per_m = CurvatureAt(s_min_m_ + kRoadSampleM * i);
  }
  samples_[back] = {origin[0], origin[1], heading_rad, samples_[back].curvature_per_m};
  // Midpoint integration of heading' = curvature, position' = (cos, sin)(heading).
  for (int i = back; i + 1 < static_cast<int>(samples_.size()); ++i) {
    RoadPoint& a = samples_[i];
    RoadPoint& b = samples_[i + 1];
    b.heading_rad = a.heading_rad + 0.5 * kRoadSampleM * (a.curvature_per_m + b.curvature_per_m);
    const double mid = 0.5 * (a.heading_rad + b.heading_rad);
    b.x = a.x + kRoadSampleM * std::cos(mid);
    b.y = a.y + kRoadSampleM * std::sin(mid);
  }
  for (int i = back; i > 0; --i) {
    RoadPoint& a = samples_[i];
    RoadPoint& b = samples_[i - 1];
    b.heading_rad = a.heading_rad - 0.5 * kRoadSampleM * (a.curvature_per_m + b.curvature_per_m);
    const double mid = 0.5 * (a.heading_rad + b.heading_rad);
    b.x = a.x - kRoadSampleM * std::cos(mid);
    b.y = a.y - kRoadSampleM * std::sin(mid);
  }
}

RoadPath RoadPath::Random(Rng& rng, double s_min_m, double s_max_m, const Vec2& origin,
                          double heading_rad) {
  std::vector<CurvatureKnot> knots = {{0.0, 0.0}};
  double s = 0.0;
  double relative_heading = 0.0;  // heading change since s = 0
  while (s < s_max_m) {
    s += rng.Uniform(20.0, 70.0);  // straight
    const double curvature = 1.0 / rng.Uniform(45.0, 120.0);
    double angle = rng.Uniform(20.0, 80.0) * M_PI / 180.0;
    double sign = rng.Bernoulli(0.5) ? 1.0 : -1.0;
    if (std::fabs(relative_heading + sign * angle) > kMaxHeadingDeviationRad) sign = -sign;
    angle = std::min(angle, kMaxHeadingDeviationRad - sign * relative_heading);
    // The two transitions turn by curvature * kTransitionM together; the arc does the rest.
    const double arc_m = std::max(0.0, angle / curvature - kTransitionM);
    relative_heading += sign * curvature * (arc_m + kTransitionM);
    knots.push_back({s, 0.0});
    knots.push_back({s + kTransitionM, sign * curvature});
    knots.push_back({s + kTransitionM + arc_m, sign * curvature});
    knots.push_back({s + 2.0 * kTransitionM + arc_m, 0.0});
    s += 2.0 * kTransitionM + arc_m;
  }
  return RoadPath(s_min_m, s_max_m, origin, heading_rad, std::move(knots));
}

double RoadPath::CurvatureAt(double s_m) const {
  if (knots_.empty()) return 0.0;
  if (s_m <= knots_.front().s_m) return knots_.front().curvature_per_m;
  for (size_t i = 1; i < knots_.size(); ++i) {
    const CurvatureKnot& a = knots_[i - 1];
    const CurvatureKnot& b = knots_[i];
    if (s_m <= b.s_m) {
      const double span = b.s_m - a.s_m;
      return span <= 0.0 ? b.curvature_per_m
                         : a.curvature_per_m +
                               (b.curvature_per_m - a.curvature_per_m) * (s_m - a.s_m) / span;
    }
  }
  return knots_.back().curvature_per_m;
}

RoadPoint RoadPath::At(double s_m) const {
  const double u = (s_m - s_min_m_) / kRoadSampleM;
  const int last = static_cast<int>(samples_.size()) - 1;
  if (u <= 0.0 || u >= last) {
    const RoadPoint& end = u <= 0.0 ? samples_.front() : samples_.back();
    const double ds = u <= 0.0 ? s_m - s_min_m_ : s_m - s_max_m();
    return {end.x + ds * std::cos(end.heading_rad), end.y + ds * std::sin(end.heading_rad),
            end.heading_rad, 0.0};
  }
  const int i = std::min(static_cast<int>(u), last - 1);
  const double f = u - i;
  const RoadPoint& a = samples_[i];
  const RoadPoint& b = samples_[i + 1];
  return {a.x + f * (b.x - a.x), a.y + f * (b.y - a.y),
          a.heading_rad + f * (b.heading_rad - a.heading_rad),
          a.curvature_per_m + f * (b.curvature_per_m - a.curvature_per_m)};
}

Vec2 RoadPath::Position(double s_m, double d_m) const {
  const RoadPoint p = At(s_m);
  return {p.x - d_m * std::sin(p.heading_rad), p.y + d_m * std::cos(p.heading_rad)};
}

RoadPath::Coord RoadPath::Project(double x, double y, int* hint) const {
  const int last_segment = static_cast<int>(samples_.size()) - 2;
  int i = std::clamp(*hint, 0, last_segment);
  int previous_step = 0;
  double dx = 0.0, dy = 0.0, tx = 1.0, ty = 0.0, along = 0.0;
  for (;;) {
    const RoadPoint& a = samples_[i];
    const RoadPoint& b = samples_[i + 1];
    tx = (b.x - a.x) / kRoadSampleM;
    ty = (b.y - a.y) / kRoadSampleM;
    dx = x - a.x;
    dy = y - a.y;
    along = dx * tx + dy * ty;
    int step = 0;
    if (along < 0.0 && i > 0) step = -1;
    if (along > kRoadSampleM && i < last_segment) step = 1;
    // Stop at the ends, inside the segment, or where the search would turn back (the outer
    // side of a bend, between two segments' perpendiculars).
    if (step == 0 || step == -previous_step) break;
    previous_step = step;
    i += step;
  }
  *hint = i;
  return {s_min_m_ + kRoadSampleM * i + along, tx * dy - ty * dx};
}

}  // namespace mambabev
