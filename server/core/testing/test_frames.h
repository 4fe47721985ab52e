// Frames for the server core's unit tests: small, valid raw-RGB frames that tests then mutate.
// Header-only; used by *_test.cpp only.
#pragma once

#include <string>
#include <vector>

#include "server/core/frame.h"
#include "server/core/frame_validator.h"
#include "server/core/preprocessor.h"

namespace mambabev::server::testing {

constexpr int kTestImageWidth = 8;
constexpr int kTestImageHeight = 4;

// One camera, CAM_FRONT, raw RGB 8x4 of mid-grey (128), so with mean 128 / std 1 the normalised
// image is all zeros. Ego pose: 1 m/s forward along global x (x = timestamp in seconds).
inline FrameRequest TestFrame(const std::string& session, int64_t timestamp_us, bool start,
                              int cameras = 1) {
  FrameRequest f;
  f.session_id = session;
  f.timestamp_us = timestamp_us;
  f.start_of_scene = start;
  f.ego_pose.translation = {static_cast<double>(timestamp_us) * 1e-6, 0.0, 0.0};
  for (int i = 0; i < cameras; ++i) {
    CameraInput cam;
    cam.name = NuScenesCameraNames()[static_cast<size_t>(i)];
    cam.encoding = ImageEncoding::kRawRgb8;
    cam.width = kTestImageWidth;
    cam.height = kTestImageHeight;
    cam.data.assign(static_cast<size_t>(kTestImageWidth * kTestImageHeight * 3), static_cast<char>(128));
    cam.intrinsics = {10.0, 0.0, 4.0, 0.0, 10.0, 2.0, 0.0, 0.0, 1.0};
    f.cameras.push_back(std::move(cam));
  }
  return f;
}

inline FrameValidatorOptions TestValidatorOptions(int cameras = 1) {
  FrameValidatorOptions o;
  o.camera_names.assign(NuScenesCameraNames().begin(), NuScenesCameraNames().begin() + cameras);
  o.max_detections = 100;
  return o;
}

// Content = padded = the raw test image's size; mean 128, std 1.
inline PreprocessorOptions TestPreprocessorOptions() {
  PreprocessorOptions o;
  o.content_width = o.image_width = kTestImageWidth;
  o.content_height = o.image_height = kTestImageHeight;
  o.mean = {128.0f, 128.0f, 128.0f};
  o.std = {1.0f, 1.0f, 1.0f};
  return o;
}

}  // namespace mambabev::server::testing
