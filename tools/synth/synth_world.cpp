#include "tools/synth/synth_world.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

#include "base/rng.h"
#include "scene/scene.h"
#include "tools/synth/object_catalog.h"
#include "tools/synth/road_layout.h"

namespace mambabev {

double EgoSpeedProfile::Speed(double t_s) const {
  return mean_mps + amplitude_mps * std::sin(omega_radps * t_s + phase_rad);
}

double EgoSpeedProfile::Acceleration(double t_s) const {
  return amplitude_mps * omega_radps * std::cos(omega_radps * t_s + phase_rad);
}

double EgoSpeedProfile::Distance(double t_s) const {
  if (omega_radps == 0.0) return Speed(0.0) * t_s;
  return mean_mps * t_s - amplitude_mps / omega_radps *
                              (std::cos(omega_radps * t_s + phase_rad) - std::cos(phase_rad));
}

SynthWorld::SynthWorld(RoadPath road, EgoSpeedProfile ego_speed)
    : road_(std::move(road)), ego_speed_(ego_speed) {}

void SynthWorld::AddObject(SynthObject object) {
  meshes_.push_back(
      BuildObjectMesh(object.class_index, object.size_wlh, object.with_rider, object.brightness));
  double radius = 0.0;
  for (const MeshFace& f : meshes_.back().faces) {
    for (int i = 0; i < f.num_corners; ++i) {
      const Vec3& c = f.corners[i];
      radius = std::max(radius, std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]));
    }
  }
  radii_.push_back(radius);
  objects_.push_back(std::move(object));
}

Pose SynthWorld::EgoPose(double t_s) const {
  const RoadPoint p = road_.At(EgoS(t_s));
  Pose pose;
  pose.translation = {p.x, p.y, 0.0};
  pose.rotation = YawToQuaternion(p.heading_rad);
  return pose;
}

ObjectState SynthWorld::ObjectAt(size_t i, double t_s) const {
  const SynthObject& o = objects_[i];
  const double s = o.s0_m + o.speed_mps * t_s;
  const RoadPoint p = road_.At(s);
  const Vec2 xy = road_.Position(s, o.d_m);
  return {{xy[0], xy[1], 0.5 * o.size_wlh[2]}, p.heading_rad + o.yaw_offset_rad};
}

namespace {

enum class LaneKind { kTraffic, kParking, kWalk, kStanding, kEgoAhead, kEgoBehind };

using ClassWeights = std::array<double, kNumDetectionClasses>;
//                                  car  truck bus trail cveh  ped moto bike cone barr
constexpr ClassWeights kTrafficMix = {50, 12, 6, 2, 4, 0, 10, 8, 0, 0};
constexpr ClassWeights kParkingMix = {40, 8, 3, 3, 8, 0, 7, 10, 12, 10};
constexpr ClassWeights kWalkMix = {0, 0, 0, 0, 0, 1, 0, 0, 0, 0};
constexpr ClassWeights kStandingMix = {0, 0, 0, 0, 0, 55, 5, 20, 10, 10};
constexpr ClassWeights kEgoAheadMix = {80, 0, 0, 0, 0, 0, 20, 0, 0, 0};
constexpr ClassWeights kEgoBehindMix = {0, 0, 0, 0, 40, 0, 0, 60, 0, 0};

struct LaneSpec {
  double d_m;
  int direction;  // +1 along +s, -1 against, 0 static
  LaneKind kind;
  double speed_lo_mps, speed_hi_mps;
  double share;  // of SynthOptions::objects; the ego's lane groups have fixed gaps instead
  const ClassWeights* mix;
};

// The ego's lane holds only a group ahead that is faster than the ego can drive (12 m/s) and
// one behind that is slower than it (5 m/s), so the ego never reaches either.
const std::vector<LaneSpec>& Lanes() {
  static const std::vector<LaneSpec> kLanes = {
      {-3.25, 0, LaneKind::kParking, 0, 0, 0.14, &kParkingMix},
      {0.0, 1, LaneKind::kEgoAhead, 12.5, 13.0, 0.0, &kEgoAheadMix},
      {0.0, 1, LaneKind::kEgoBehind, 2.5, 4.5, 0.0, &kEgoBehindMix},
      {3.5, 1, LaneKind::kTraffic, 5.0, 11.0, 0.13, &kTrafficMix},
      {7.0, -1, LaneKind::kTraffic, 6.0, 12.0, 0.13, &kTrafficMix},
      {10.5, -1, LaneKind::kTraffic, 2.5, 7.0, 0.12, &kTrafficMix},
      {13.75, 0, LaneKind::kParking, 0, 0, 0.12, &kParkingMix},
      {-5.6, 1, LaneKind::kWalk, 1.0, 1.5, 0.05, &kWalkMix},
      {-6.6, -1, LaneKind::kWalk, 1.0, 1.5, 0.05, &kWalkMix},
      {-7.9, 0, LaneKind::kStanding, 0, 0, 0.08, &kStandingMix},
      {16.1, 1, LaneKind::kWalk, 1.0, 1.5, 0.05, &kWalkMix},
      {17.1, -1, LaneKind::kWalk, 1.0, 1.5, 0.05, &kWalkMix},
      {18.2, 0, LaneKind::kStanding, 0, 0, 0.08, &kStandingMix},
  };
  return kLanes;
}

// Gaps between the objects of the ego's lane groups (m).
constexpr double kEgoGroupGapLoM = 15.0, kEgoGroupGapHiM = 45.0;

bool IsEgoGroup(const LaneSpec& lane) {
  return lane.kind == LaneKind::kEgoAhead || lane.kind == LaneKind::kEgoBehind;
}

// A box footprint on the ground at one time.
struct Footprint {
  double x, y, yaw, half_l, half_w;
};

bool Overlap(const Footprint& a, const Footprint& b) {
  const double dx = b.x - a.x, dy = b.y - a.y;
  const double ra = std::hypot(a.half_l, a.half_w), rb = std::hypot(b.half_l, b.half_w);
  if (dx * dx + dy * dy > (ra + rb) * (ra + rb)) return false;
  const double axes[4][2] = {{std::cos(a.yaw), std::sin(a.yaw)},
                             {-std::sin(a.yaw), std::cos(a.yaw)},
                             {std::cos(b.yaw), std::sin(b.yaw)},
                             {-std::sin(b.yaw), std::cos(b.yaw)}};
  for (const auto& n : axes) {
    auto radius = [&n](const Footprint& f) {
      const double c = std::cos(f.yaw), s = std::sin(f.yaw);
      return f.half_l * std::fabs(c * n[0] + s * n[1]) + f.half_w * std::fabs(-s * n[0] + c * n[1]);
    };
    if (std::fabs(dx * n[0] + dy * n[1]) > radius(a) + radius(b)) return false;
  }
  return true;
}

// Extent of an object along the road and half its extent across it, from its heading offset.
double AlongExtent(const SynthObject& o) {
  return std::fabs(std::cos(o.yaw_offset_rad)) * o.size_wlh[1] +
         std::fabs(std::sin(o.yaw_offset_rad)) * o.size_wlh[0];
}
double HalfAcross(const SynthObject& o) {
  return 0.5 * (std::fabs(std::sin(o.yaw_offset_rad)) * o.size_wlh[1] +
                std::fabs(std::cos(o.yaw_offset_rad)) * o.size_wlh[0]);
}

constexpr double kFootprintMarginM = 0.1;
// The ego's footprint for the overlap checks: a 5.5 m x 2.0 m envelope from 1.6 m behind the
// ego origin (nuScenes: the rear axle) to 3.9 m ahead of it; it holds VAD's planning ego box
// (4.084 m x 1.85 m centred 0.5 m ahead).
constexpr double kEgoHalfLengthM = 2.75, kEgoHalfWidthM = 1.0, kEgoCentreAheadM = 1.15;

class WorldBuilder {
 public:
  WorldBuilder(const SynthOptions& options, Rng* rng, SynthWorld* world)
      : options_(options), rng_(*rng), world_(*world) {
    for (int k = 0; k < options.frames; ++k) {
      for (int j = 0; j <= kFutureSteps; ++j) {
        check_times_.push_back(k / options.hz + j * kFutureStepS);
      }
    }
    std::sort(check_times_.begin(), check_times_.end());
    check_times_.erase(std::unique(check_times_.begin(), check_times_.end()), check_times_.end());
    for (double t : check_times_) {
      const Pose p = world_.EgoPose(t);
      const double yaw = QuaternionYaw(p.rotation);
      ego_s_.push_back(world_.EgoS(t));
      ego_track_.push_back({p.translation[0] + kEgoCentreAheadM * std::cos(yaw),
                            p.translation[1] + kEgoCentreAheadM * std::sin(yaw), yaw,
                            kEgoHalfLengthM + kFootprintMarginM,
                            kEgoHalfWidthM + kFootprintMarginM});
    }
  }

  void FillLanes() {
    for (const LaneSpec& lane : Lanes()) FillLane(lane);
  }

  // Adds a static object of every class that no frame annotates yet, near the ego at a random
  // frame (pedestrians on a sidewalk, the other classes in a parking strip).
  void CoverAllClasses() {
    for (int c = 0; c < kNumDetectionClasses; ++c) {
      if (ClassAnnotated(c)) continue;
      for (int attempt = 0; attempt < 200; ++attempt) {
        const int k = static_cast<int>(rng_.UniformInt(0, options_.frames - 1));
        const LaneKind kind = c == kClassPedestrian ? LaneKind::kStanding : LaneKind::kParking;
        std::vector<const LaneSpec*> lanes;
        for (const LaneSpec& lane : Lanes()) {
          if (lane.kind == kind) lanes.push_back(&lane);
        }
        const LaneSpec& lane = *lanes[rng_.UniformInt(0, static_cast<int64_t>(lanes.size()) - 1)];
        SynthObject o = MakeObject(lane, c, 0.0);
        o.s0_m = world_.EgoS(k / options_.hz) + rng_.Uniform(-45.0, 45.0);
        if (TryAdd(o)) break;
      }
    }
  }

 private:
  static double MinGap(const LaneSpec& lane) { return lane.direction != 0 ? 3.0 : 0.8; }

  void FillLane(const LaneSpec& lane) {
    if (options_.objects <= 0) return;
    const double speed =
        lane.direction == 0 ? 0.0 : rng_.Uniform(lane.speed_lo_mps, lane.speed_hi_mps);
    const double v = lane.direction * speed;
    // Arc lengths at t = 0 that bring an object within reach of the ego at some frame.
    double s_lo = std::numeric_limits<double>::infinity(), s_hi = -s_lo;
    for (int k = 0; k < options_.frames; ++k) {
      const double t = check_times_[k];
      s_lo = std::min(s_lo, world_.EgoS(t) - v * t);
      s_hi = std::max(s_hi, world_.EgoS(t) - v * t);
    }
    const double reach = kAnnotatedHalfRangeM + 10.0;
    s_lo -= reach;
    s_hi += reach;
    if (lane.kind == LaneKind::kEgoAhead) s_lo = 15.0, s_hi = std::min(s_hi, 110.0);
    if (lane.kind == LaneKind::kEgoBehind) s_lo = std::max(s_lo, -110.0), s_hi = -15.0;
    ClassWeights weights = *lane.mix;
    double weight_sum = 0.0, mean_extent = 0.0;
    for (int c = 0; c < kNumDetectionClasses; ++c) {
      const ClassStyle& st = StyleOf(c);
      if (lane.direction != 0 && (speed < st.min_speed_mps || speed > st.max_speed_mps)) {
        weights[c] = 0.0;
      }
      weight_sum += weights[c];
      mean_extent += weights[c] * StyleOf(c).size_wlh[1];
    }
    if (weight_sum <= 0.0) return;
    mean_extent /= weight_sum;
    // Gaps averaging what puts share * objects of the lane in 102.4 m of road.
    double gap_lo = kEgoGroupGapLoM, gap_hi = kEgoGroupGapHiM;
    if (!IsEgoGroup(lane)) {
      const double mean_gap = std::max(
          MinGap(lane), 2.0 * kAnnotatedHalfRangeM / (lane.share * options_.objects) - mean_extent);
      gap_lo = 0.25 * mean_gap;
      gap_hi = 1.75 * mean_gap;
    }
    const std::vector<double> w(weights.begin(), weights.end());
    double s = s_lo + rng_.Uniform(0.0, gap_hi);
    while (s < s_hi) {
      SynthObject o = MakeObject(lane, rng_.Weighted(w), v);
      const double extent = AlongExtent(o);
      o.s0_m = s + 0.5 * extent;
      TryAdd(o);
      s += extent + std::max(MinGap(lane), rng_.Uniform(gap_lo, gap_hi));
    }
  }

  SynthObject MakeObject(const LaneSpec& lane, int c, double v) {
    SynthObject o;
    o.class_index = c;
    const ClassStyle& st = StyleOf(c);
    for (int k = 0; k < 3; ++k) o.size_wlh[k] = st.size_wlh[k] * rng_.Uniform(0.92, 1.08);
    const bool cycle = c == kClassMotorcycle || c == kClassBicycle;
    o.speed_mps = v;
    o.with_rider = cycle && v != 0.0;
    if (cycle && !o.with_rider) o.size_wlh[2] *= kParkedCycleHeight;
    o.brightness = rng_.Uniform(0.9, 1.1);
    if (v != 0.0) {
      o.yaw_offset_rad = v < 0.0 ? M_PI : 0.0;
    } else if (c == kClassTrafficCone || (c == kClassPedestrian)) {
      o.yaw_offset_rad = rng_.Uniform(-M_PI, M_PI);
    } else if (c == kClassBarrier) {
      o.yaw_offset_rad = 0.5 * M_PI + rng_.Uniform(-0.05, 0.05);
    } else {
      const bool reversed = c != kClassBus && rng_.Bernoulli(0.25);
      o.yaw_offset_rad = (reversed ? M_PI : 0.0) + rng_.Uniform(-0.06, 0.06);
    }
    // Parked objects stand against the curb; others keep near their lane's centre.
    const double half = HalfAcross(o);
    if (lane.kind == LaneKind::kParking) {
      o.d_m = lane.d_m < 0.0 ? kRoadRightEdgeM + kCurbWidthM + half
                             : kRoadLeftEdgeM - kCurbWidthM - half;
    } else {
      o.d_m = lane.d_m + (IsEgoGroup(lane) ? 0.0 : rng_.Uniform(-0.2, 0.2));
    }
    return o;
  }

  Footprint FootprintAt(const SynthObject& o, double t) const {
    const double s = o.s0_m + o.speed_mps * t;
    const Vec2 xy = world_.road().Position(s, o.d_m);
    return {xy[0], xy[1], world_.road().At(s).heading_rad + o.yaw_offset_rad,
            0.5 * o.size_wlh[1] + kFootprintMarginM, 0.5 * o.size_wlh[0] + kFootprintMarginM};
  }

  // Arc-length distance (along the centreline) below which two objects may touch: their
  // extents, stretched for lanes 18 m inside a 45 m curve, plus a margin.
  static double ReachM(double extent_a, double extent_b) { return extent_a + extent_b + 3.0; }

  // Indices of the check times in [t0, t1].
  std::pair<size_t, size_t> TimeRange(double t0, double t1) const {
    return {static_cast<size_t>(std::lower_bound(check_times_.begin(), check_times_.end(), t0) -
                                check_times_.begin()),
            static_cast<size_t>(std::upper_bound(check_times_.begin(), check_times_.end(), t1) -
                                check_times_.begin())};
  }

  // Whether `o` overlaps the accepted object `b` at some check time: only the times when
  // their arc lengths (linear in t) are within reach are tested.
  bool OverlapsObject(const SynthObject& o, const std::vector<Footprint>& track,
                      const SynthObject& b) const {
    if (std::fabs(o.d_m - b.d_m) > HalfAcross(o) + HalfAcross(b) + 1.5) return false;
    const double reach = ReachM(AlongExtent(o), AlongExtent(b));
    const double d0 = o.s0_m - b.s0_m, dv = o.speed_mps - b.speed_mps;
    double t0 = -1.0, t1 = check_times_.back() + 1.0;
    if (dv == 0.0) {
      if (std::fabs(d0) >= reach) return false;
    } else {
      t0 = (-reach - d0) / dv;
      t1 = (reach - d0) / dv;
      if (t0 > t1) std::swap(t0, t1);
    }
    const auto [lo, hi] = TimeRange(t0, t1);
    for (size_t i = lo; i < hi; ++i) {
      if (Overlap(track[i], FootprintAt(b, check_times_[i]))) return true;
    }
    return false;
  }

  bool TryAdd(SynthObject o) {
    std::vector<Footprint> track;
    track.reserve(check_times_.size());
    for (double t : check_times_) track.push_back(FootprintAt(o, t));
    const double ego_reach = ReachM(AlongExtent(o), 2.0 * (kEgoHalfLengthM + kEgoCentreAheadM));
    for (size_t i = 0; i < track.size(); ++i) {
      if (std::fabs(o.s0_m + o.speed_mps * check_times_[i] - ego_s_[i]) < ego_reach &&
          Overlap(track[i], ego_track_[i])) {
        return false;
      }
    }
    for (const SynthObject& b : world_.objects()) {
      if (OverlapsObject(o, track, b)) return false;
    }
    o.instance_id = HexToken(DeriveSeed(options_.seed, options_.scene_index),
                             DeriveSeed(0x1d5ULL, world_.objects().size()));
    world_.AddObject(std::move(o));
    return true;
  }

  bool ClassAnnotated(int c) const {
    for (size_t j = 0; j < world_.objects().size(); ++j) {
      if (world_.objects()[j].class_index != c) continue;
      for (int k = 0; k < options_.frames; ++k) {
        const double t = k / options_.hz;
        const Vec3 p =
            InverseTransformPoint(world_.EgoPose(t), world_.ObjectAt(j, t).center_global);
        if (std::fabs(p[0]) <= kAnnotatedHalfRangeM && std::fabs(p[1]) <= kAnnotatedHalfRangeM) {
          return true;
        }
      }
    }
    return false;
  }

  const SynthOptions& options_;
  Rng& rng_;
  SynthWorld& world_;
  std::vector<double> check_times_;  // frame times and their future steps, ascending
  std::vector<double> ego_s_;        // the ego's arc length at check_times_
  std::vector<Footprint> ego_track_;
};

}  // namespace

SynthWorld GenerateWorld(const SynthOptions& options) {
  Rng rng(DeriveSeed(options.seed, options.scene_index));
  EgoSpeedProfile speed;
  speed.mean_mps = rng.Uniform(7.5, 9.5);
  speed.amplitude_mps = rng.Uniform(0.5, 2.5);
  speed.omega_radps = 2.0 * M_PI / rng.Uniform(12.0, 30.0);
  speed.phase_rad = rng.Uniform(0.0, 2.0 * M_PI);
  const Vec2 origin = {rng.Uniform(300.0, 1500.0), rng.Uniform(300.0, 1500.0)};
  const double heading = rng.Uniform(-M_PI, M_PI);
  // The road must cover every object at every check time: objects within reach of the ego
  // move at most 13 m/s for the scene and the future horizon.
  const double duration = (options.frames - 1) / options.hz + kFutureSteps * kFutureStepS + 1.0;
  const double margin = kAnnotatedHalfRangeM + 30.0 + 13.0 * duration;
  RoadPath road =
      RoadPath::Random(rng, -margin, speed.Distance(duration) + margin, origin, heading);
  SynthWorld world(std::move(road), speed);
  WorldBuilder builder(options, &rng, &world);
  builder.FillLanes();
  if (options.objects >= kNumDetectionClasses) builder.CoverAllClasses();
  return world;
}

}  // namespace mambabev
