#include "tools/synth/synth_world.h"

#include <gtest/gtest.h>

#include <cmath>
#include <set>

#include "base/rng.h"
#include "scene/scene.h"
#include "tools/synth/object_catalog.h"

namespace mambabev {
namespace {

TEST(RoadPathTest, ArcOfConstantCurvature) {
  const double radius = 50.0;
  const RoadPath road(-10.0, 200.0, {10.0, 20.0}, 0.0, {{0.0, 1.0 / radius}});
  // A quarter circle to the left ends at (R, R) from the start, heading +90 degrees.
  const RoadPoint p = road.At(0.5 * M_PI * radius);
  EXPECT_NEAR(p.x, 10.0 + radius, 1e-3);
  EXPECT_NEAR(p.y, 20.0 + radius, 1e-3);
  EXPECT_NEAR(p.heading_rad, 0.5 * M_PI, 1e-9);
  // d = R on the inside of the arc is its centre.
  const Vec2 centre = road.Position(0.5 * M_PI * radius, radius);
  EXPECT_NEAR(centre[0], 10.0, 1e-3);
  EXPECT_NEAR(centre[1], 20.0 + radius, 1e-3);
}

TEST(RoadPathTest, ProjectInvertsPosition) {
  Rng rng(9);
  const RoadPath road = RoadPath::Random(rng, -100.0, 400.0, {0.0, 0.0}, 1.0);
  int hint = 0;
  for (int i = 0; i < 500; ++i) {
    const double s = rng.Uniform(-50.0, 350.0), d = rng.Uniform(-20.0, 20.0);
    const Vec2 xy = road.Position(s, d);
    const RoadPath::Coord c = road.Project(xy[0], xy[1], &hint);
    // s is exact to about |d| * curvature * kRoadSampleM (<= 0.22 m here): the segments' chords
    // and the interpolated headings differ by up to a sample's turn.
    EXPECT_NEAR(c.s_m, s, 20.0 * kRoadSampleM / 45.0) << "s " << s << " d " << d;
    EXPECT_NEAR(c.d_m, d, 5e-3) << "s " << s << " d " << d;
  }
}

TEST(RoadPathTest, RandomRoadKeepsItsGeneralDirection) {
  Rng rng(11);
  const RoadPath road = RoadPath::Random(rng, -50.0, 2000.0, {0.0, 0.0}, 0.4);
  bool curved = false;
  for (double s = 0.0; s < 2000.0; s += 5.0) {
    const RoadPoint p = road.At(s);
    EXPECT_LE(std::fabs(p.heading_rad - 0.4), (75.0 + 16.0) * M_PI / 180.0) << "s " << s;
    EXPECT_LE(std::fabs(p.curvature_per_m), 1.0 / 45.0 + 1e-12);
    curved |= std::fabs(p.curvature_per_m) > 1e-3;
  }
  EXPECT_TRUE(curved);
}

// Footprint overlap of two boxes on the ground (separating axis test).
bool Overlap(const Vec2& ca, double yaw_a, double hl_a, double hw_a, const Vec2& cb, double yaw_b,
             double hl_b, double hw_b) {
  const double axes[4] = {yaw_a, yaw_a + 0.5 * M_PI, yaw_b, yaw_b + 0.5 * M_PI};
  for (double ax : axes) {
    const double nx = std::cos(ax), ny = std::sin(ax);
    auto extent = [&](double yaw, double hl, double hw) {
      return hl * std::fabs(std::cos(yaw) * nx + std::sin(yaw) * ny) +
             hw * std::fabs(-std::sin(yaw) * nx + std::cos(yaw) * ny);
    };
    const double dist = std::fabs((cb[0] - ca[0]) * nx + (cb[1] - ca[1]) * ny);
    if (dist > extent(yaw_a, hl_a, hw_a) + extent(yaw_b, hl_b, hw_b)) return false;
  }
  return true;
}

SynthOptions Options(uint64_t seed, int frames, int objects) {
  SynthOptions o;
  o.seed = seed;
  o.frames = frames;
  o.objects = objects;
  return o;
}

TEST(GenerateWorldTest, NoTwoObjectsAndNoObjectAndEgoOverlap) {
  for (uint64_t seed : {1, 2, 3}) {
    const SynthOptions options = Options(seed, 12, 60);
    const SynthWorld world = GenerateWorld(options);
    const auto& objects = world.objects();
    for (int k = 0; k < options.frames; ++k) {
      for (int j = 0; j <= kFutureSteps; ++j) {
        const double t = k / options.hz + j * kFutureStepS;
        const Pose ego = world.EgoPose(t);
        const double ego_yaw = QuaternionYaw(ego.rotation);
        // VAD's planning box of the ego: 4.084 m x 1.85 m, centred 0.5 m ahead of the origin.
        const Vec2 ego_c = {ego.translation[0] + 0.5 * std::cos(ego_yaw),
                            ego.translation[1] + 0.5 * std::sin(ego_yaw)};
        std::vector<ObjectState> states;
        for (size_t i = 0; i < objects.size(); ++i) states.push_back(world.ObjectAt(i, t));
        for (size_t a = 0; a < objects.size(); ++a) {
          const Vec2 ca = {states[a].center_global[0], states[a].center_global[1]};
          const double hl = 0.5 * objects[a].size_wlh[1], hw = 0.5 * objects[a].size_wlh[0];
          ASSERT_FALSE(Overlap(ca, states[a].yaw_global, hl, hw, ego_c, ego_yaw, 2.042, 0.925))
              << "seed " << seed << " t " << t << " object " << a << " overlaps the ego";
          for (size_t b = a + 1; b < objects.size(); ++b) {
            const Vec2 cb = {states[b].center_global[0], states[b].center_global[1]};
            ASSERT_FALSE(Overlap(ca, states[a].yaw_global, hl, hw, cb, states[b].yaw_global,
                                 0.5 * objects[b].size_wlh[1], 0.5 * objects[b].size_wlh[0]))
                << "seed " << seed << " t " << t << " objects " << a << " and " << b;
          }
        }
      }
    }
  }
}

TEST(GenerateWorldTest, EveryClassIsAnnotatedInSomeFrame) {
  for (uint64_t seed : {4, 5, 6, 7}) {
    const SynthOptions options = Options(seed, 4, 30);
    const SynthWorld world = GenerateWorld(options);
    std::set<int> seen;
    for (int k = 0; k < options.frames; ++k) {
      const Pose ego = world.EgoPose(k / options.hz);
      for (size_t i = 0; i < world.objects().size(); ++i) {
        const Vec3 c = InverseTransformPoint(ego, world.ObjectAt(i, k / options.hz).center_global);
        if (std::fabs(c[0]) <= kAnnotatedHalfRangeM && std::fabs(c[1]) <= kAnnotatedHalfRangeM) {
          seen.insert(world.objects()[i].class_index);
        }
      }
    }
    EXPECT_EQ(seen.size(), static_cast<size_t>(kNumDetectionClasses)) << "seed " << seed;
  }
}

TEST(GenerateWorldTest, SpeedsSizesAndRidersArePlausiblePerClass) {
  const SynthWorld world = GenerateWorld(Options(8, 20, 80));
  std::set<std::string> ids;
  for (const SynthObject& o : world.objects()) {
    const ClassStyle& st = StyleOf(o.class_index);
    const double speed = std::fabs(o.speed_mps);
    if (speed > 0.0) {
      EXPECT_GE(speed, st.min_speed_mps) << DetectionClassNames()[o.class_index];
      EXPECT_LE(speed, st.max_speed_mps) << DetectionClassNames()[o.class_index];
    }
    if (o.class_index == kClassTrafficCone || o.class_index == kClassBarrier) {
      EXPECT_EQ(o.speed_mps, 0.0);
    }
    if (o.class_index == kClassPedestrian && speed > 0.0) {
      EXPECT_GE(speed, 1.0);
      EXPECT_LE(speed, 1.5);
    }
    const bool cycle = o.class_index == kClassMotorcycle || o.class_index == kClassBicycle;
    EXPECT_EQ(o.with_rider, cycle && speed > 0.0);
    const double height = st.size_wlh[2] * (cycle && !o.with_rider ? kParkedCycleHeight : 1.0);
    EXPECT_NEAR(o.size_wlh[0] / st.size_wlh[0], 1.0, 0.081);
    EXPECT_NEAR(o.size_wlh[1] / st.size_wlh[1], 1.0, 0.081);
    EXPECT_NEAR(o.size_wlh[2] / height, 1.0, 0.081);
    EXPECT_EQ(o.instance_id.size(), 32u);
    EXPECT_TRUE(ids.insert(o.instance_id).second) << "repeated id " << o.instance_id;
  }
  for (double t = 0.0; t < 10.0; t += 0.25) {
    EXPECT_GE(world.ego_speed().Speed(t), 5.0);
    EXPECT_LE(world.ego_speed().Speed(t), 12.0);
  }
}

TEST(GenerateWorldTest, DeterministicFromSeedAndSceneIndex) {
  SynthOptions o = Options(21, 6, 40);
  const SynthWorld a = GenerateWorld(o), b = GenerateWorld(o);
  ASSERT_EQ(a.objects().size(), b.objects().size());
  for (size_t i = 0; i < a.objects().size(); ++i) {
    EXPECT_EQ(a.objects()[i].instance_id, b.objects()[i].instance_id);
    EXPECT_EQ(a.objects()[i].s0_m, b.objects()[i].s0_m);
    EXPECT_EQ(a.objects()[i].size_wlh, b.objects()[i].size_wlh);
  }
  EXPECT_EQ(a.EgoPose(2.5).translation, b.EgoPose(2.5).translation);
  o.scene_index = 1;
  const SynthWorld c = GenerateWorld(o);
  EXPECT_NE(a.EgoPose(0.0).translation, c.EgoPose(0.0).translation);
  EXPECT_NE(a.objects()[0].instance_id, c.objects()[0].instance_id);
}

TEST(GenerateWorldTest, ObjectsCountFollowsTheOption) {
  SynthOptions o = Options(30, 1, 0);
  EXPECT_TRUE(GenerateWorld(o).objects().empty());
  for (int target : {20, 60}) {
    o.objects = target;
    double annotated = 0.0;
    int frames = 0;
    for (uint64_t seed = 30; seed < 36; ++seed) {
      o.seed = seed;
      const SynthWorld world = GenerateWorld(o);
      const Pose ego = world.EgoPose(0.0);
      for (size_t i = 0; i < world.objects().size(); ++i) {
        const Vec3 c = InverseTransformPoint(ego, world.ObjectAt(i, 0.0).center_global);
        annotated +=
            std::fabs(c[0]) <= kAnnotatedHalfRangeM && std::fabs(c[1]) <= kAnnotatedHalfRangeM;
      }
      ++frames;
    }
    EXPECT_NEAR(annotated / frames, target, 0.3 * target) << "objects=" << target;
  }
}

}  // namespace
}  // namespace mambabev
