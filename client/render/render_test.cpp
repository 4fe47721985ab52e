#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "client/render/bev_plot.h"
#include "client/render/camera_mosaic.h"

namespace mambabev::client {
namespace {

std::string TempFile(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          ("render_test_" + std::to_string(::getpid()) + "_" + name))
      .string();
}

// Largest per-channel difference in the 5 x 5 patch around `p`.
int PatchDifference(const cv::Mat& a, const cv::Mat& b, cv::Point p) {
  const cv::Rect patch = cv::Rect(p.x - 2, p.y - 2, 5, 5) & cv::Rect(0, 0, a.cols, a.rows);
  cv::Mat diff;
  cv::absdiff(a(patch), b(patch), diff);
  double max = 0;
  cv::minMaxLoc(diff.reshape(1), nullptr, &max);
  return static_cast<int>(max);
}

v1::Detection CarAt(double x, double y, double z) {
  v1::Detection d;
  d.set_class_name("car");
  d.set_score(0.9f);
  v1::Box3d* b = d.mutable_ego_box();
  b->mutable_center()->set_x(x);
  b->mutable_center()->set_y(y);
  b->mutable_center()->set_z(z);
  b->set_width(1.9);
  b->set_length(4.6);
  b->set_height(1.6);
  b->set_yaw(0.4);
  b->mutable_velocity()->set_x(2.0);
  return d;
}

TEST(BevPlotTest, PngHasThePlotSizeAndShowsTheDetection) {
  BevPlotOptions options;
  options.half_range_m = 40.0;
  options.pixels_per_m = 5.0;
  const cv::Mat empty = RenderBev({}, {}, "t", options);
  const BevBox box = BevBoxFromDetection(CarAt(20.0, 8.0, 1.0));
  const cv::Mat plot = RenderBev({box}, {}, "t", options);
  const std::string path = TempFile("bev.png");
  ASSERT_TRUE(cv::imwrite(path, plot));
  const cv::Mat decoded = cv::imread(path, cv::IMREAD_COLOR);
  std::filesystem::remove(path);
  ASSERT_FALSE(decoded.empty());
  EXPECT_EQ(decoded.cols, 400);
  EXPECT_EQ(decoded.rows, 400);
  // Ego x is up, ego y is left: (20, 8) lies above and left of the centre.
  const cv::Point2d centre = BevPixel(options, 20.0, 8.0);
  EXPECT_DOUBLE_EQ(centre.x, 200.0 - 8.0 * 5.0);
  EXPECT_DOUBLE_EQ(centre.y, 200.0 - 20.0 * 5.0);
  EXPECT_GT(PatchDifference(decoded, empty, centre), 60);
  // A point well away from the box is untouched.
  EXPECT_EQ(PatchDifference(decoded, empty, BevPixel(options, -25.0, -25.0)), 0);
}

TEST(BevPlotTest, GroundTruthHasItsOwnColour) {
  GroundTruthBox truth;
  truth.center_ego = {-15.0, -10.0, 1.0};
  truth.size_wlh = {1.9, 4.6, 1.6};
  truth.yaw_ego = 0.0;
  BevPlotOptions options;
  v1::Detection still = CarAt(15.0, 10.0, 1.0);
  still.mutable_ego_box()->clear_velocity();  // no arrow over the centre
  const cv::Mat plot = RenderBev({BevBoxFromDetection(still)},
                                 {BevBoxFromGroundTruth(truth)}, "", options);
  const cv::Vec3b gt = plot.at<cv::Vec3b>(BevPixel(options, -15.0, -10.0));
  const cv::Vec3b det = plot.at<cv::Vec3b>(BevPixel(options, 15.0, 10.0));
  EXPECT_GT(gt[1], gt[2]);    // green over red
  EXPECT_GT(det[2], det[0]);  // orange: red over blue
  EXPECT_NE(gt, det);
}

TEST(BevPlotTest, DrawsForecastsAndThePlanFromTheResult) {
  v1::FrameResult result;
  v1::Detection* car = result.add_detections();
  *car = CarAt(20.0, -20.0, 1.0);
  car->mutable_ego_box()->clear_velocity();
  for (const double probability : {0.9, 0.01}) {  // the second mode is below the cut
    v1::Forecast* f = car->add_forecasts();
    f->set_probability(static_cast<float>(probability));
    for (int t = 1; t <= 6; ++t) {
      v1::TrajectoryPoint* p = f->add_points();
      p->mutable_ego_position()->set_x(20.0 + 2.0 * t);
      p->mutable_ego_position()->set_y(probability > 0.5 ? -20.0 : -20.0 - 2.0 * t);
    }
  }
  for (int t = 1; t <= 6; ++t) {
    v1::TrajectoryPoint* p = result.mutable_plan()->add_points();
    p->mutable_ego_position()->set_x(3.0 * t);
    p->mutable_ego_position()->set_y(1.0 * t);
  }
  const BevTrajectories t = BevTrajectoriesFromResult(result);
  ASSERT_EQ(t.forecasts.size(), 1u);
  ASSERT_EQ(t.forecasts[0].points.size(), 7u);  // the centre, then 6 steps
  EXPECT_EQ(t.forecasts[0].points[0], cv::Point2d(20.0, -20.0));
  EXPECT_EQ(t.forecasts[0].points[6], cv::Point2d(32.0, -20.0));
  ASSERT_EQ(t.plan.size(), 7u);
  EXPECT_EQ(t.plan[0], cv::Point2d(0.0, 0.0));

  BevPlotOptions options;
  const std::vector<BevBox> boxes = {BevBoxFromDetection(*car)};
  const cv::Mat plain = RenderBev(boxes, {}, "", options);
  const cv::Mat drawn = RenderBev(boxes, {}, "", options, t);
  // The likely mode ahead of the car is magenta (blue and red over green), the plan's last dot
  // yellow (green and red over blue); the unlikely mode's end is not drawn.
  const cv::Vec3b mode = drawn.at<cv::Vec3b>(BevPixel(options, 30.0, -20.0));
  EXPECT_GT(mode[0], mode[1] + 100);
  EXPECT_GT(mode[2], mode[1] + 100);
  const cv::Vec3b plan = drawn.at<cv::Vec3b>(BevPixel(options, 18.0, 6.0));
  EXPECT_GT(plan[1], plan[0] + 100);
  EXPECT_GT(plan[2], plan[0] + 100);
  EXPECT_EQ(PatchDifference(drawn, plain, BevPixel(options, 32.0, -32.0)), 0);
}

// Six cameras with nuScenes names, all 1.7 m ahead of the ego origin looking forward (optical z =
// ego x), 320 x 180 pixels, focal length 160.
std::vector<CameraFrame> ForwardCameras() {
  const char* names[] = {"CAM_FRONT",     "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT",
                         "CAM_BACK",      "CAM_BACK_LEFT",   "CAM_BACK_RIGHT"};
  std::vector<CameraFrame> cameras;
  for (const char* name : names) {
    CameraFrame c;
    c.name = name;
    c.width = 320;
    c.height = 180;
    c.intrinsics = {160.0, 0.0, 160.0, 0.0, 160.0, 90.0, 0.0, 0.0, 1.0};
    c.camera_to_ego.translation = {1.7, 0.0, 1.5};
    c.camera_to_ego.rotation = {0.5, -0.5, 0.5, -0.5};
    cameras.push_back(c);
  }
  return cameras;
}

TEST(CameraMosaicTest, ProjectsThroughTheCalibration) {
  const CameraFrame camera = ForwardCameras()[0];
  // 10 m ahead of the camera, 1 m left and 0.5 m below it.
  const std::optional<cv::Point2d> p = ProjectToImage(camera, {11.7, 1.0, 1.0});
  ASSERT_TRUE(p.has_value());
  EXPECT_NEAR(p->x, 160.0 - 16.0, 1e-9);
  EXPECT_NEAR(p->y, 90.0 + 8.0, 1e-9);
  EXPECT_FALSE(ProjectToImage(camera, {-5.0, 0.0, 1.5}).has_value());
  EXPECT_FALSE(ProjectToImage(camera, {1.75, 0.0, 1.5}).has_value());  // inside the near plane
}

TEST(CameraMosaicTest, JpegIsThreeByTwoTilesWithTheBoxDrawn) {
  const std::vector<CameraFrame> cameras = ForwardCameras();
  const std::vector<cv::Mat> images(6, cv::Mat(180, 320, CV_8UC3, cv::Scalar(90, 90, 90)));
  MosaicOptions options;
  options.tile_width = 160;
  const cv::Mat empty = RenderCameraMosaic(cameras, images, {}, options);
  const v1::Detection car = CarAt(15.0, 2.0, 1.0);
  const cv::Mat mosaic = RenderCameraMosaic(cameras, images, {car}, options);
  const std::string path = TempFile("mosaic.jpg");
  ASSERT_TRUE(cv::imwrite(path, mosaic));
  const cv::Mat decoded = cv::imread(path, cv::IMREAD_COLOR);
  std::filesystem::remove(path);
  ASSERT_FALSE(decoded.empty());
  EXPECT_EQ(decoded.cols, 3 * 160);
  EXPECT_EQ(decoded.rows, 2 * 90);

  EXPECT_EQ(MosaicSlots(cameras), (std::vector<int>{1, 2, 0, 4, 3, 5}));
  const cv::Size tile = MosaicTileSize({320, 180}, options);
  EXPECT_EQ(tile, cv::Size(160, 90));
  const std::optional<cv::Point2d> centre = ProjectToImage(cameras[0], {15.0, 2.0, 1.0});
  ASSERT_TRUE(centre.has_value());
  // CAM_FRONT is the middle tile of the top row, drawn at half size.
  const cv::Point in_mosaic(static_cast<int>(tile.width + centre->x / 2),
                            static_cast<int>(centre->y / 2));
  EXPECT_GT(PatchDifference(decoded, empty, in_mosaic), 60);
  // The same spot of a back-row tile shows the box too (all cameras look forward here).
  EXPECT_GT(PatchDifference(mosaic, empty, in_mosaic + cv::Point(0, tile.height)), 60);
}

TEST(CameraMosaicTest, BoxesBehindTheCamerasAreNotDrawn) {
  const std::vector<CameraFrame> cameras = ForwardCameras();
  const std::vector<cv::Mat> images(6, cv::Mat(180, 320, CV_8UC3, cv::Scalar(90, 90, 90)));
  const cv::Mat empty = RenderCameraMosaic(cameras, images, {});
  // Mirrored through the camera, this box would land in the middle of every image.
  const cv::Mat behind = RenderCameraMosaic(cameras, images, {CarAt(-15.0, 0.0, 1.5)});
  EXPECT_EQ(cv::norm(behind, empty, cv::NORM_INF), 0.0);
  // A box reaching across the camera's plane is clipped, not dropped.
  const cv::Mat straddling = RenderCameraMosaic(cameras, images, {CarAt(1.0, 0.0, 1.5)});
  EXPECT_GT(cv::norm(straddling, empty, cv::NORM_INF), 0.0);
}

}  // namespace
}  // namespace mambabev::client
