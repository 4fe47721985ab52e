#include "server/core/preprocessor.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <limits>

#include <torch/torch.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "model/core/ego_motion.h"
#include "server/core/image_header.h"
#include "server/core/testing/test_frames.h"

namespace mambabev::server {
namespace {

// Four constant quadrants (given in RGB): top-left red, top-right green, bottom-left blue,
// bottom-right grey; encoded with OpenCV (which expects BGR).
cv::Mat QuadrantsBgr(int width, int height) {
  cv::Mat img(height, width, CV_8UC3);
  const int hw = width / 2, hh = height / 2;
  img(cv::Rect(0, 0, hw, hh)).setTo(cv::Scalar(0, 0, 200));         // red
  img(cv::Rect(hw, 0, hw, hh)).setTo(cv::Scalar(0, 200, 0));        // green
  img(cv::Rect(0, hh, hw, hh)).setTo(cv::Scalar(200, 0, 0));        // blue
  img(cv::Rect(hw, hh, hw, hh)).setTo(cv::Scalar(100, 100, 100));   // grey
  return img;
}

// A smooth image (gradients), for comparing decode paths without aliasing.
cv::Mat SmoothBgr(int width, int height) {
  cv::Mat img(height, width, CV_8UC3);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x)
      img.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uint8_t>(255 * x / width),
                                          static_cast<uint8_t>(255 * y / height),
                                          static_cast<uint8_t>(128 + 100 * std::sin(x * 0.01 + y * 0.02)));
  return img;
}

std::string Encode(const std::string& ext, const cv::Mat& bgr, int jpeg_quality = 95) {
  std::vector<uint8_t> bytes;
  EXPECT_TRUE(cv::imencode(ext, bgr, bytes, {cv::IMWRITE_JPEG_QUALITY, jpeg_quality}));
  return std::string(bytes.begin(), bytes.end());
}

FrameRequest OneCamera(ImageEncoding encoding, std::string data, int width, int height) {
  FrameRequest f = testing::TestFrame("s", 1, true);
  f.cameras[0].encoding = encoding;
  f.cameras[0].data = std::move(data);
  f.cameras[0].width = width;
  f.cameras[0].height = height;
  f.cameras[0].intrinsics = {100.0, 0.0, 32.0, 0.0, 90.0, 16.0, 0.0, 0.0, 1.0};
  return f;
}

// Content 32x16 padded to 40x24, mean 100 / std 50 (RGB order unless bgr).
PreprocessorOptions Options() {
  PreprocessorOptions o;
  o.content_width = 32;
  o.content_height = 16;
  o.image_width = 40;
  o.image_height = 24;
  o.mean = {100.0f, 100.0f, 100.0f};
  o.std = {50.0f, 50.0f, 50.0f};
  return o;
}

TEST(PreprocessorTest, ReducedDecodeFactorIsTheLargestThatFits) {
  EXPECT_EQ(ReducedDecodeFactor(1600, 900, 800, 450), 2);  // tiny preset: exactly half
  EXPECT_EQ(ReducedDecodeFactor(1600, 900, 224, 126), 4);  // small preset
  EXPECT_EQ(ReducedDecodeFactor(1600, 900, 200, 112), 8);
  EXPECT_EQ(ReducedDecodeFactor(1600, 900, 801, 450), 1);
  EXPECT_EQ(ReducedDecodeFactor(1600, 900, 1600, 900), 1);
}

TEST(PreprocessorTest, PngIsResizedNormalisedInRgbOrderAndPaddedWithZeros) {
  const Preprocessor pre = Preprocessor::Create(Options()).value();
  // Freed memory of the output's size, full of NaN: malloc is likely to hand it out again, so
  // padding that is not written shows up.
  torch::full({1, 3, 24, 40}, std::numeric_limits<float>::quiet_NaN());
  const PreprocessedFrame out =
      pre.Run(OneCamera(ImageEncoding::kPng, Encode(".png", QuadrantsBgr(64, 32)), 64, 32)).value();
  ASSERT_EQ(out.images.sizes(), (std::vector<int64_t>{1, 3, 24, 40}));
  const auto px = out.images.accessor<float, 4>();
  // Quadrant centres of the 32x16 content: (8, 4) red, (24, 4) green, (8, 12) blue, (24, 12) grey.
  const float hi = (200.0f - 100.0f) / 50.0f, lo = -2.0f, grey = 0.0f;
  constexpr float kTol = 1e-5f;  // (v - mean) / std is computed as v * (1 / std) - mean / std
  EXPECT_NEAR(px[0][0][4][8], hi, kTol);
  EXPECT_NEAR(px[0][1][4][8], lo, kTol);
  EXPECT_NEAR(px[0][2][4][8], lo, kTol);
  EXPECT_NEAR(px[0][1][4][24], hi, kTol);
  EXPECT_NEAR(px[0][0][4][24], lo, kTol);
  EXPECT_NEAR(px[0][2][12][8], hi, kTol);
  EXPECT_NEAR(px[0][0][12][24], grey, kTol);
  // Padding: right of the content and below it.
  EXPECT_EQ(out.images.index({0, torch::indexing::Slice(), torch::indexing::Slice(), torch::indexing::Slice(32)})
                .abs()
                .max()
                .item<float>(),
            0.0f);
  EXPECT_EQ(out.images.index({0, torch::indexing::Slice(), torch::indexing::Slice(16)}).abs().max().item<float>(),
            0.0f);
}

TEST(PreprocessorTest, BgrOptionSwapsChannels) {
  PreprocessorOptions o = Options();
  o.bgr = true;
  const Preprocessor pre = Preprocessor::Create(o).value();
  const PreprocessedFrame out =
      pre.Run(OneCamera(ImageEncoding::kPng, Encode(".png", QuadrantsBgr(64, 32)), 64, 32)).value();
  const auto px = out.images.accessor<float, 4>();
  EXPECT_NEAR(px[0][2][4][8], 2.0f, 1e-5);   // red is channel 2 in BGR
  EXPECT_NEAR(px[0][0][12][8], 2.0f, 1e-5);  // blue is channel 0
}

TEST(PreprocessorTest, JpegQuadrantsDecodeAtReducedScaleToTheExpectedColours) {
  const Preprocessor pre = Preprocessor::Create(Options()).value();
  // 128x64 -> 32x16 takes the 1/4 DCT-scaled decode.
  const PreprocessedFrame out =
      pre.Run(OneCamera(ImageEncoding::kJpeg, Encode(".jpg", QuadrantsBgr(128, 64)), 0, 0)).value();
  const auto px = out.images.accessor<float, 4>();
  constexpr float kTol = 6.0f / 50.0f;  // six grey levels of JPEG error
  EXPECT_NEAR(px[0][0][4][8], 2.0f, kTol);
  EXPECT_NEAR(px[0][1][4][8], -2.0f, kTol);
  EXPECT_NEAR(px[0][1][4][24], 2.0f, kTol);
  EXPECT_NEAR(px[0][2][12][8], 2.0f, kTol);
  EXPECT_NEAR(px[0][0][12][24], 0.0f, kTol);
}

TEST(PreprocessorTest, ReducedDecodeMatchesFullDecodeAndResize) {
  PreprocessorOptions o = Options();
  o.content_width = o.image_width = 200;
  o.content_height = o.image_height = 112;
  const FrameRequest frame = OneCamera(ImageEncoding::kJpeg, Encode(".jpg", SmoothBgr(400, 225)), 0, 0);
  const PreprocessedFrame fast = Preprocessor::Create(o).value().Run(frame).value();
  o.reduced_decode = false;
  const PreprocessedFrame full = Preprocessor::Create(o).value().Run(frame).value();
  const torch::Tensor diff = (fast.images - full.images).abs() * 50.0f;  // grey levels
  EXPECT_LT(diff.mean().item<float>(), 1.5f);
  EXPECT_LT(diff.max().item<float>(), 12.0f);
  EXPECT_TRUE(torch::equal(fast.ego2img, full.ego2img));
}

TEST(PreprocessorTest, IntrinsicsAreScaledPerAxisAndComposedWithTheCameraPose) {
  const Preprocessor pre = Preprocessor::Create(Options()).value();
  FrameRequest f = OneCamera(ImageEncoding::kPng, Encode(".png", QuadrantsBgr(64, 48)), 64, 48);
  f.cameras[0].intrinsics = {100.0, 1.0, 32.0, 0.0, 90.0, 24.0, 0.0, 0.0, 1.0};
  f.cameras[0].cam_to_ego.translation = {1.5, -0.5, 1.6};
  f.cameras[0].cam_to_ego.rotation = {0.5, -0.5, 0.5, -0.5};  // camera looking along ego +x
  const PreprocessedFrame out = pre.Run(f).value();
  // sx = 32 / 64, sy = 16 / 48.
  Mat4 k = Identity4();
  k[0] = {50.0, 0.5, 16.0, 0.0};
  k[1] = {0.0, 30.0, 8.0, 0.0};
  const Mat4 expected = Multiply(k, RigidInverse(PoseMatrix(f.cameras[0].cam_to_ego)));
  const auto m = out.ego2img.accessor<float, 3>();
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) EXPECT_NEAR(m[0][i][j], expected[i][j], 1e-4) << i << "," << j;
  // A point 10 m ahead on the optical axis lands on the principal point.
  const double p[4] = {11.5, -0.5, 1.6, 1.0};
  double q[3] = {0, 0, 0};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 4; ++j) q[i] += m[0][i][j] * p[j];
  EXPECT_NEAR(q[0] / q[2], 16.0, 1e-4);
  EXPECT_NEAR(q[1] / q[2], 8.0, 1e-4);
}

TEST(PreprocessorTest, RawRgbIsTakenInRgbOrder) {
  PreprocessorOptions o = Options();
  o.content_width = o.image_width = 2;
  o.content_height = o.image_height = 1;
  const Preprocessor pre = Preprocessor::Create(o).value();
  const std::string rgb = {char(200), char(0), char(100), char(0), char(150), char(50)};
  const PreprocessedFrame out = pre.Run(OneCamera(ImageEncoding::kRawRgb8, rgb, 2, 1)).value();
  EXPECT_TRUE(torch::allclose(out.images[0].flatten(),
                              torch::tensor({2.0f, -2.0f, -2.0f, 1.0f, 0.0f, -1.0f}), 0.0, 1e-5));
}

TEST(PreprocessorTest, UndecodableImageIsInvalidArgumentNamingTheCamera) {
  const Preprocessor pre = Preprocessor::Create(Options()).value();
  const std::string jpeg = Encode(".jpg", QuadrantsBgr(64, 32));
  const std::string header = jpeg.substr(0, jpeg.find("\xFF\xDA"));  // cut before the scan
  ASSERT_TRUE(ReadImageHeader(ImageEncoding::kJpeg, header).ok());
  FrameRequest f = testing::TestFrame("s", 1, true, 2);
  f.cameras[1] = OneCamera(ImageEncoding::kJpeg, header, 0, 0).cameras[0];
  f.cameras[1].name = "CAM_FRONT_RIGHT";
  const absl::Status s = pre.Run(f).status();
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.message().rfind("cameras[1].data: ", 0), 0u) << s.message();
}

TEST(PreprocessorTest, CreateValidatesOptions) {
  PreprocessorOptions o = Options();
  o.image_width = 31;
  EXPECT_EQ(Preprocessor::Create(o).status().message(),
            "image_width x image_height must hold the content 32x16; was 31x24");
  o = Options();
  o.std[1] = 0.0f;
  EXPECT_EQ(Preprocessor::Create(o).status().message(), "std[1] must be positive; was 0");
}

// Threads of this process now.
int ProcessThreads() {
  int threads = 0;
  for (const auto& entry : std::filesystem::directory_iterator("/proc/self/task")) {
    (void)entry;
    ++threads;
  }
  return threads;
}

// OpenCV's pool starts its threads at the first parallel loop, e.g. a resize to a large image:
// bounded to one thread, the resize runs on the calling thread and starts none.
TEST(PreprocessorTest, OneOpenCvThreadResizesOnTheCallingThreadAlone) {
  ASSERT_EQ(SetOpenCvThreads(1).value(), 1);
  PreprocessorOptions o = Options();
  o.content_width = o.image_width = 800;
  o.content_height = o.image_height = 450;
  const Preprocessor pre = Preprocessor::Create(o).value();
  const int threads_before = ProcessThreads();
  ASSERT_TRUE(pre.Run(testing::TestFrame("s", 1, true)).ok());  // 8x4 raw RGB, resized
  EXPECT_EQ(ProcessThreads(), threads_before);
  EXPECT_EQ(SetOpenCvThreads(2).value(), 2);
  EXPECT_GE(SetOpenCvThreads(0).value(), 1);  // OpenCV's default: its count of the cores
  EXPECT_EQ(SetOpenCvThreads(-1).status().code(), absl::StatusCode::kInvalidArgument);
  ASSERT_EQ(SetOpenCvThreads(1).value(), 1);
}

}  // namespace
}  // namespace mambabev::server
