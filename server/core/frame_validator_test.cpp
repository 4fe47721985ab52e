#include "server/core/frame_validator.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "server/core/image_header.h"
#include "server/core/testing/test_frames.h"

namespace mambabev::server {
namespace {

std::string Encode(const std::string& ext, int width, int height) {
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(10, 200, 30));
  std::vector<uint8_t> bytes;
  EXPECT_TRUE(cv::imencode(ext, img, bytes));
  return std::string(bytes.begin(), bytes.end());
}

FrameRequest ValidFrame() { return testing::TestFrame("scene-1_a:b.c", 1000, true, 6); }

FrameValidatorOptions SixCameraOptions() {
  FrameValidatorOptions o = testing::TestValidatorOptions(6);
  o.max_image_width_px = 64;
  o.max_image_height_px = 32;
  o.max_encoded_image_bytes = 4096;
  return o;
}

FrameValidator SixCameraValidator() { return FrameValidator::Create(SixCameraOptions()).value(); }

struct Case {
  const char* name;
  std::function<void(FrameRequest&)> mutate;
  const char* message_prefix;  // the field path (and more) the message must start with
};

TEST(FrameValidatorTest, ValidFramesPass) {
  const FrameValidator v = SixCameraValidator();
  EXPECT_TRUE(v.Validate(ValidFrame()).ok()) << v.Validate(ValidFrame());
  FrameRequest jpeg = ValidFrame();
  jpeg.cameras[2].encoding = ImageEncoding::kJpeg;
  jpeg.cameras[2].data = Encode(".jpg", 16, 8);
  jpeg.cameras[2].width = jpeg.cameras[2].height = 0;
  jpeg.cameras[3].encoding = ImageEncoding::kPng;
  jpeg.cameras[3].data = Encode(".png", 16, 8);
  jpeg.cameras[3].width = 16;
  jpeg.cameras[3].height = 8;
  jpeg.can = CanSignals{};
  EXPECT_TRUE(v.Validate(jpeg).ok()) << v.Validate(jpeg);
}

TEST(FrameValidatorTest, EveryRuleIsInvalidArgumentNamingTheField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<Case> cases = {
      {"empty session", [](FrameRequest& f) { f.session_id = ""; }, "session_id: must be 1..128"},
      {"long session", [](FrameRequest& f) { f.session_id = std::string(129, 'a'); }, "session_id: "},
      {"bad char", [](FrameRequest& f) { f.session_id = "a b"; }, "session_id: "},
      {"negative time", [](FrameRequest& f) { f.timestamp_us = -1; }, "timestamp_us: must be non-negative"},
      {"nan translation", [nan](FrameRequest& f) { f.ego_pose.translation[1] = nan; },
       "ego_pose.translation[1]: must be finite"},
      {"non-unit ego", [](FrameRequest& f) { f.ego_pose.rotation = {1.01, 0, 0, 0}; },
       "ego_pose.rotation: must be a unit quaternion"},
      {"nan can", [nan](FrameRequest& f) { f.can = CanSignals{}; f.can->velocity_mps[2] = nan; },
       "can.velocity_mps[2]: must be finite"},
      {"camera count", [](FrameRequest& f) { f.cameras.pop_back(); },
       "cameras: must hold 6 cameras (the model's); was 5"},
      {"camera order", [](FrameRequest& f) { std::swap(f.cameras[1].name, f.cameras[3].name); },
       "cameras[1].name: must be CAM_FRONT_RIGHT (camera 1 of the model's order); was \"CAM_BACK\""},
      {"fx", [](FrameRequest& f) { f.cameras[4].intrinsics[0] = -1.0; },
       "cameras[4].intrinsics: fx must be positive; was -1"},
      {"fy", [](FrameRequest& f) { f.cameras[0].intrinsics[4] = 0.0; },
       "cameras[0].intrinsics: fy must be positive; was 0"},
      {"K last row", [](FrameRequest& f) { f.cameras[0].intrinsics[8] = 2.0; },
       "cameras[0].intrinsics: must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"},
      {"K nan", [nan](FrameRequest& f) { f.cameras[5].intrinsics[2] = nan; },
       "cameras[5].intrinsics[2]: must be finite"},
      {"cam quaternion", [](FrameRequest& f) { f.cameras[2].cam_to_ego.rotation = {0.5, 0, 0, 0}; },
       "cameras[2].cam_to_ego.rotation: must be a unit quaternion"},
      {"cam translation", [nan](FrameRequest& f) { f.cameras[2].cam_to_ego.translation[0] = nan; },
       "cameras[2].cam_to_ego.translation[0]: must be finite"},
      {"encoding", [](FrameRequest& f) { f.cameras[1].encoding = static_cast<ImageEncoding>(7); },
       "cameras[1].encoding: must be JPEG, PNG or raw RGB8; was 7"},
      {"raw size", [](FrameRequest& f) { f.cameras[1].data.pop_back(); },
       "cameras[1].data: raw RGB must hold width * height * 3 = 96 bytes; was 95"},
      {"raw dims", [](FrameRequest& f) { f.cameras[1].width = 0; },
       "cameras[1].width: width and height must be positive for raw RGB"},
      {"raw too large", [](FrameRequest& f) {
         f.cameras[1].width = 65;
         f.cameras[1].data.resize(65 * 4 * 3);
       }, "cameras[1].data: image must be at most 64x32; was 65x4"},
      {"empty jpeg", [](FrameRequest& f) {
         f.cameras[0].encoding = ImageEncoding::kJpeg;
         f.cameras[0].data.clear();
       }, "cameras[0].data: must not be empty"},
      {"not a jpeg", [](FrameRequest& f) {
         f.cameras[0].encoding = ImageEncoding::kJpeg;
         f.cameras[0].data = Encode(".png", 16, 8);
       }, "cameras[0].data: not a JPEG image"},
      {"not a png", [](FrameRequest& f) {
         f.cameras[0].encoding = ImageEncoding::kPng;
         f.cameras[0].data = Encode(".jpg", 16, 8);
       }, "cameras[0].data: not a PNG image"},
      {"jpeg too large", [](FrameRequest& f) {
         f.cameras[0].encoding = ImageEncoding::kJpeg;
         f.cameras[0].data = Encode(".jpg", 16, 40);
         f.cameras[0].width = f.cameras[0].height = 0;
       }, "cameras[0].data: image must be at most 64x32; was 16x40"},
      {"jpeg bytes", [](FrameRequest& f) {
         f.cameras[0].encoding = ImageEncoding::kJpeg;
         f.cameras[0].data = Encode(".jpg", 16, 8) + std::string(5000, '\0');
       }, "cameras[0].data: encoded image must be at most 4096 bytes"},
      {"declared size", [](FrameRequest& f) {
         f.cameras[0].encoding = ImageEncoding::kPng;
         f.cameras[0].data = Encode(".png", 16, 8);
         f.cameras[0].width = 8;
       }, "cameras[0].width: width x height given as 8x4 but the image is 16x8"},
      {"command", [](FrameRequest& f) { f.command = static_cast<DrivingCommand>(3); }, "command: must be 0"},
      {"threshold", [](FrameRequest& f) { f.options.score_threshold = 1.5f; },
       "options.score_threshold: must be in [0, 1]; was 1.5"},
      {"threshold nan", [](FrameRequest& f) { f.options.score_threshold = std::nanf(""); },
       "options.score_threshold: must be in [0, 1]"},
      {"max detections", [](FrameRequest& f) { f.options.max_detections = 101; },
       "options.max_detections: must be in [0, 100]"},
      {"all plans", [](FrameRequest& f) { f.options.want_all_plans = true; },
       "options.want_all_plans: needs options.want_plan"},
  };
  const FrameValidator v = SixCameraValidator();
  for (const Case& c : cases) {
    FrameRequest f = ValidFrame();
    c.mutate(f);
    const absl::Status s = v.Validate(f);
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << c.name;
    EXPECT_EQ(s.message().rfind(c.message_prefix, 0), 0u) << c.name << ": " << s.message();
  }
}

TEST(FrameValidatorTest, ForecastsAndPlansNeedTheHeads) {
  FrameRequest forecasts = ValidFrame();
  forecasts.options.want_forecasts = true;
  FrameRequest plan = ValidFrame();
  plan.options.want_plan = true;
  plan.options.want_all_plans = true;
  const FrameValidator without = SixCameraValidator();
  EXPECT_EQ(without.Validate(forecasts),
            absl::FailedPreconditionError(
                "options.want_forecasts: this model has no motion head (ModelInfo.has_motion_head)"));
  EXPECT_EQ(without.Validate(plan),
            absl::FailedPreconditionError(
                "options.want_plan: this model has no planning head (ModelInfo.has_planning_head)"));
  FrameValidatorOptions o = SixCameraOptions();
  o.has_motion_head = true;
  EXPECT_TRUE(FrameValidator::Create(o)->Validate(forecasts).ok());
  EXPECT_EQ(FrameValidator::Create(o)->Validate(plan).code(), absl::StatusCode::kFailedPrecondition);
  o.has_planning_head = true;
  EXPECT_TRUE(FrameValidator::Create(o)->Validate(plan).ok());
}

TEST(FrameValidatorTest, CreateValidatesOptions) {
  FrameValidatorOptions o;
  o.camera_names = {"A", "A"};
  EXPECT_EQ(FrameValidator::Create(o).status().message(), "camera_names must not repeat a name");
  o = FrameValidatorOptions{};
  o.max_detections = 0;
  EXPECT_EQ(FrameValidator::Create(o).status().message(), "max_detections must be positive; was 0");
}

TEST(ImageHeaderTest, ReadsSizesWithoutDecodingAndRejectsTruncation) {
  const std::string jpeg = Encode(".jpg", 37, 21);
  const ImageSize j = ReadImageHeader(ImageEncoding::kJpeg, jpeg).value();
  EXPECT_EQ(j.width, 37);
  EXPECT_EQ(j.height, 21);
  const ImageSize p = ReadImageHeader(ImageEncoding::kPng, Encode(".png", 5, 3)).value();
  EXPECT_EQ(p.width, 5);
  EXPECT_EQ(p.height, 3);
  for (size_t cut : {size_t{0}, size_t{3}, size_t{20}}) {
    EXPECT_FALSE(ReadImageHeader(ImageEncoding::kJpeg, jpeg.substr(0, cut)).ok()) << cut;
  }
  EXPECT_FALSE(ReadImageHeader(ImageEncoding::kPng, Encode(".png", 5, 3).substr(0, 23)).ok());
}

}  // namespace
}  // namespace mambabev::server
