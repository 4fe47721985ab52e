#include "tools/synth/renderer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "tools/synth/lidar_counts.h"
#include "tools/synth/object_catalog.h"
#include "tools/synth/synth_scene.h"

namespace mambabev {
namespace {

constexpr int kWidth = 448, kHeight = 252;
constexpr int kFront = 0;  // CAM_FRONT in the rig

// A straight road through (100, 50) heading 0.3 rad; the ego stands at s = 0 (speed 0).
SynthWorld StraightWorld() {
  EgoSpeedProfile still;
  still.mean_mps = 0.0;
  return SynthWorld(RoadPath(-200.0, 400.0, {100.0, 50.0}, 0.3, {}), still);
}

SynthObject Object(int class_index, double s, double d, double yaw_offset, int index) {
  SynthObject o;
  o.class_index = class_index;
  o.instance_id = "object-" + std::to_string(index);
  o.size_wlh = StyleOf(class_index).size_wlh;
  o.s0_m = s;
  o.d_m = d;
  o.yaw_offset_rad = yaw_offset;
  o.with_rider = class_index == kClassMotorcycle || class_index == kClassBicycle;
  return o;
}

SynthOptions SmallOptions() {
  SynthOptions o;
  o.frames = 1;
  o.width = kWidth;
  o.height = kHeight;
  return o;
}

RenderedFrame Render(const SynthWorld& world) {
  RenderedFrame frame;
  RenderFrame(world, SmallOptions(), 0, &frame);
  return frame;
}

// Pixel of an ego-frame point in camera j of the frame, through the manifest's calibration.
std::array<int, 2> Project(const Frame& f, int j, const Vec3& p_ego) {
  const CameraFrame& cam = f.cameras[j];
  const Vec3 pc = InverseTransformPoint(cam.camera_to_ego, p_ego);
  EXPECT_GT(pc[2], 0.0);
  const auto& k = cam.intrinsics;
  return {static_cast<int>(std::floor(k[0] * pc[0] / pc[2] + k[2])),
          static_cast<int>(std::floor(k[4] * pc[1] / pc[2] + k[5]))};
}

int IdAt(const RenderTarget& t, const std::array<int, 2>& px) {
  return t.object_id[px[1] * t.width + px[0]];
}
Rgb ColorAt(const RenderTarget& t, const std::array<int, 2>& px) {
  return t.color[px[1] * t.width + px[0]];
}

// The shaded colour of a face with box-frame normal (nx, 0, 0) of an object at ego yaw 0.
Rgb ExpectedFaceColor(const Rgb& albedo, const Frame& f, double nx) {
  const Vec3 sun_ego = Rotate(Conjugate(f.ego_pose.rotation), SunDirectionGlobal());
  return ShadeFace(albedo, {nx, 0.0, 0.0}, sun_ego);
}

// A point on the face of a car's body that faces the ego, for a car centred at ego x = `x`
// straight ahead (the body spans 16% .. 56% of the height).
Vec3 CarFacingPoint(double x) {
  const Vec3& size = StyleOf(kClassCar).size_wlh;
  return {x - 0.5 * size[1], 0.0, 0.36 * size[2]};
}

int ColorDistance(const Rgb& a, const Rgb& b) {
  return std::abs(a.r - b.r) + std::abs(a.g - b.g) + std::abs(a.b - b.b);
}

TEST(RendererTest, ProjectedCentreOfEachClassLandsOnItsPixels) {
  for (int c = 0; c < kNumDetectionClasses; ++c) {
    SynthWorld world = StraightWorld();
    world.AddObject(Object(c, 10.0, 0.0, 0.0, 0));
    const RenderedFrame frame = Render(world);
    const GroundTruthBox& box = frame.frame.ground_truth->boxes.at(0);
    EXPECT_EQ(IdAt(frame.images[kFront], Project(frame.frame, kFront, box.center_ego)), 0)
        << DetectionClassNames()[c];
  }
}

TEST(RendererTest, CarBackFaceHasTheClassColourAlsoAfterJpeg) {
  SynthWorld world = StraightWorld();
  world.AddObject(Object(kClassCar, 12.0, 0.0, 0.0, 0));  // driving away: its back is seen
  const RenderedFrame frame = Render(world);
  const GroundTruthBox& box = frame.frame.ground_truth->boxes.at(0);
  EXPECT_NEAR(box.center_ego[0], 12.0, 1e-9);
  EXPECT_NEAR(box.center_ego[1], 0.0, 1e-9);
  const RenderTarget& image = frame.images[kFront];
  // Seen from the camera 1.55 m up, the box centre lies behind the car's boot lid: its pixel has
  // the class colour as lit from above.
  const Vec3 sun_ego = Rotate(Conjugate(frame.frame.ego_pose.rotation), SunDirectionGlobal());
  EXPECT_EQ(ColorAt(image, Project(frame.frame, kFront, box.center_ego)),
            ShadeFace(StyleOf(kClassCar).color, {0.0, 0.0, 1.0}, sun_ego));
  const std::array<int, 2> px = Project(frame.frame, kFront, CarFacingPoint(12.0));
  const Rgb expected = ExpectedFaceColor(BackColor(StyleOf(kClassCar).color), frame.frame, -1.0);
  EXPECT_EQ(ColorAt(image, px), expected);
  // The written JPEG (quality 90) keeps the colour within a few levels.
  const std::vector<uint8_t> bytes = EncodeJpeg(image);
  ASSERT_FALSE(bytes.empty());
  const cv::Mat decoded = cv::imdecode(bytes, cv::IMREAD_COLOR);
  const cv::Vec3b got = decoded.at<cv::Vec3b>(px[1], px[0]);
  EXPECT_LE(ColorDistance({got[2], got[1], got[0]}, expected), 15);
}

TEST(RendererTest, FrontAndBackFacesShowHeading) {
  SynthWorld away = StraightWorld(), towards = StraightWorld();
  away.AddObject(Object(kClassCar, 12.0, 0.0, 0.0, 0));
  towards.AddObject(Object(kClassCar, 12.0, 0.0, M_PI, 0));
  const RenderedFrame a = Render(away), b = Render(towards);
  const std::array<int, 2> px = Project(a.frame, kFront, CarFacingPoint(12.0));
  const Rgb back = ColorAt(a.images[kFront], px), front = ColorAt(b.images[kFront], px);
  EXPECT_EQ(back, ExpectedFaceColor(BackColor(StyleOf(kClassCar).color), a.frame, -1.0));
  // Turned around, the face towards the camera is the front (normal -x in the ego frame).
  EXPECT_EQ(front, ExpectedFaceColor(FrontColor(StyleOf(kClassCar).color), b.frame, -1.0));
  EXPECT_GT(ColorDistance(front, back), 150);
  EXPECT_NEAR(std::fabs(b.frame.ground_truth->boxes[0].yaw_ego), M_PI, 1e-9);
}

TEST(RendererTest, NearObjectHidesFarOneWhateverTheDrawingOrder) {
  for (bool near_first : {true, false}) {
    SynthWorld world = StraightWorld();
    const SynthObject car = Object(kClassCar, 10.0, 0.0, 0.0, 0);
    const SynthObject bus = Object(kClassBus, 30.0, 0.0, 0.0, 1);
    world.AddObject(near_first ? car : bus);
    world.AddObject(near_first ? bus : car);
    const int car_id = near_first ? 0 : 1, bus_id = 1 - car_id;
    const RenderedFrame frame = Render(world);
    const RenderTarget& image = frame.images[kFront];
    const std::array<int, 2> car_px = Project(frame.frame, kFront, CarFacingPoint(10.0));
    EXPECT_EQ(IdAt(image, car_px), car_id) << "near_first " << near_first;
    EXPECT_EQ(ColorAt(image, car_px),
              ExpectedFaceColor(BackColor(StyleOf(kClassCar).color), frame.frame, -1.0));
    // The bus shows above the car.
    EXPECT_EQ(IdAt(image, Project(frame.frame, kFront, {30.0 - 5.5, 0.0, 3.0})), bus_id);
  }
}

TEST(RendererTest, BoxCornersOfABusLandOnItsPixels) {
  SynthWorld world = StraightWorld();
  world.AddObject(Object(kClassBus, 20.0, 3.5, 0.0, 0));
  const RenderedFrame frame = Render(world);
  const GroundTruthBox& box = frame.frame.ground_truth->boxes.at(0);
  const std::array<int, 2> centre = Project(frame.frame, kFront, box.center_ego);
  const Quat q = YawToQuaternion(box.yaw_ego);
  const double hl = 0.5 * box.size_wlh[1], hw = 0.5 * box.size_wlh[0], hh = 0.5 * box.size_wlh[2];
  // The bus body fills its box from 10% of the height up (wheels below).
  for (double z : {hh, -hh + 0.15 * 2.0 * hh}) {
    for (double x : {-hl, hl}) {
      for (double y : {-hw, hw}) {
        const Vec3 r = Rotate(q, {x, y, z});
        const std::array<int, 2> px =
            Project(frame.frame, kFront,
                    {box.center_ego[0] + r[0], box.center_ego[1] + r[1], box.center_ego[2] + r[2]});
        // Three pixels towards the centre: inside the silhouette, off its edge.
        const double du = centre[0] - px[0], dv = centre[1] - px[1], n = std::hypot(du, dv);
        const std::array<int, 2> inside = {px[0] + static_cast<int>(std::lround(3 * du / n)),
                                           px[1] + static_cast<int>(std::lround(3 * dv / n))};
        EXPECT_EQ(IdAt(frame.images[kFront], inside), 0) << "corner " << x << " " << y << " " << z;
      }
    }
  }
}

TEST(RendererTest, OnlyAnnotatedObjectsAreDrawn) {
  SynthWorld world = StraightWorld();
  world.AddObject(Object(kClassBus, 60.0, 0.0, 0.0, 0));  // beyond the 51.2 m square
  const RenderedFrame frame = Render(world);
  EXPECT_TRUE(frame.frame.ground_truth->boxes.empty());
  for (const RenderTarget& image : frame.images) {
    for (int32_t id : image.object_id) ASSERT_EQ(id, kNoObject);
  }
}

TEST(RasterizerTest, ClipsAtTheNearPlane) {
  PinholeCamera cam;
  cam.width = 64;
  cam.height = 48;
  cam.fx = cam.fy = 40.0;
  cam.cx = 32.0;
  cam.cy = 24.0;
  RenderTarget target(64, 48);
  std::fill(target.inv_depth.begin(), target.inv_depth.end(), 0.0f);
  std::fill(target.object_id.begin(), target.object_id.end(), kNoObject);
  // A floor 1 m below the camera from 5 m behind it to 30 m ahead.
  const Vec3 floor[4] = {{-3, 1, -5}, {3, 1, -5}, {3, 1, 30}, {-3, 1, 30}};
  DrawPolygon(cam, floor, 4, {10, 20, 30}, 7, &target);
  EXPECT_EQ(target.object_id[47 * 64 + 32], 7);          // the bottom row sees the floor near by
  EXPECT_EQ(target.object_id[10 * 64 + 32], kNoObject);  // above the horizon
  // Depth at the bottom row: the ray through v = 47.5 meets y = 1 at z = fy / (47.5 - cy).
  EXPECT_NEAR(1.0 / target.inv_depth[47 * 64 + 32], 40.0 / 23.5, 1e-4);
}

TEST(LidarCountsTest, NearBoxesGetMorePointsAndHideWhatIsBehind) {
  const EgoBox car{{10.0, 0.0, 0.85}, {1.9, 4.6, 1.7}, 0.0};
  const EgoBox far_car{{40.0, 12.0, 0.85}, {1.9, 4.6, 1.7}, 0.3};
  const EgoBox hidden_cone{{20.0, 0.0, 0.45}, {0.4, 0.4, 0.9}, 0.0};
  const std::vector<int> alone = CountLidarHits({hidden_cone});
  EXPECT_GT(alone[0], 0);
  const std::vector<int> counts = CountLidarHits({car, far_car, hidden_cone});
  EXPECT_GT(counts[0], counts[1]);
  EXPECT_GT(counts[1], 0);
  EXPECT_EQ(counts[2], 0);
  EXPECT_EQ(CountLidarHits({{{90.0, 0.0, 0.85}, {1.9, 4.6, 1.7}, 0.0}})[0], 0);  // out of range
  EXPECT_EQ(RadarPointsProxy(kClassPedestrian, 100), 0);
  EXPECT_EQ(RadarPointsProxy(kClassCar, 0), 0);
  EXPECT_EQ(RadarPointsProxy(kClassCar, 95), 4);
}

}  // namespace
}  // namespace mambabev
