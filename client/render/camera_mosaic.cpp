#include "client/render/camera_mosaic.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "scene/geometry.h"

namespace mambabev::client {
namespace {

constexpr int kColumns = 3;
constexpr int kRows = 2;
const std::array<const char*, 6> kDriverView = {"CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT",
                                                "CAM_BACK_LEFT",  "CAM_BACK",  "CAM_BACK_RIGHT"};
const cv::Scalar kBoxColour(0, 150, 255);

cv::Point2d ToPixel(const CameraFrame& camera, const Vec3& p) {
  const auto& k = camera.intrinsics;
  return {(k[0] * p[0] + k[1] * p[1] + k[2] * p[2]) / p[2],
          (k[3] * p[0] + k[4] * p[1] + k[5] * p[2]) / p[2]};
}

// The 8 corners of an ego-frame box, ego frame.
std::array<Vec3, 8> BoxCorners(const v1::Box3d& box) {
  const double c = std::cos(box.yaw()), s = std::sin(box.yaw());
  std::array<Vec3, 8> out;
  for (int i = 0; i < 8; ++i) {
    const double dx = (i & 1 ? 0.5 : -0.5) * box.length();
    const double dy = (i & 2 ? 0.5 : -0.5) * box.width();
    const double dz = (i & 4 ? 0.5 : -0.5) * box.height();
    out[i] = {box.center().x() + c * dx - s * dy, box.center().y() + s * dx + c * dy,
              box.center().z() + dz};
  }
  return out;
}

// Draws the detection into `tile` (the camera's image scaled by `scale`).
void DrawBox(const CameraFrame& camera, const v1::Box3d& box, const cv::Point2d& scale,
             cv::Mat& tile) {
  const std::array<Vec3, 8> corners = BoxCorners(box);
  std::array<Vec3, 8> in_camera;
  for (int i = 0; i < 8; ++i) in_camera[i] = InverseTransformPoint(camera.camera_to_ego, corners[i]);
  auto scaled = [&](const Vec3& p) {
    const cv::Point2d px = ToPixel(camera, p);
    return cv::Point2d(px.x * scale.x, px.y * scale.y);
  };
  // Corners differing in one bit are joined by an edge.
  for (int a = 0; a < 8; ++a) {
    for (int bit = 1; bit < 8; bit <<= 1) {
      const int b = a | bit;
      if (b == a) continue;
      Vec3 p = in_camera[a], q = in_camera[b];
      if (p[2] < kNearPlaneM && q[2] < kNearPlaneM) continue;
      if (p[2] < kNearPlaneM || q[2] < kNearPlaneM) {
        if (p[2] < kNearPlaneM) std::swap(p, q);
        const double t = (p[2] - kNearPlaneM) / (p[2] - q[2]);
        for (int k = 0; k < 3; ++k) q[k] = p[k] + t * (q[k] - p[k]);
      }
      cv::line(tile, scaled(p), scaled(q), kBoxColour, 1, cv::LINE_AA);
    }
  }
  const Vec3 centre =
      InverseTransformPoint(camera.camera_to_ego, {box.center().x(), box.center().y(),
                                                   box.center().z()});
  if (centre[2] >= kNearPlaneM) cv::circle(tile, scaled(centre), 3, kBoxColour, cv::FILLED);
}

}  // namespace

std::optional<cv::Point2d> ProjectToImage(const CameraFrame& camera, const Vec3& point_ego) {
  const Vec3 p = InverseTransformPoint(camera.camera_to_ego, point_ego);
  if (p[2] < kNearPlaneM) return std::nullopt;
  return ToPixel(camera, p);
}

std::vector<int> MosaicSlots(const std::vector<CameraFrame>& cameras) {
  std::vector<int> slots;
  std::vector<bool> taken(kDriverView.size(), false);
  for (const CameraFrame& camera : cameras) {
    const auto it = std::find(kDriverView.begin(), kDriverView.end(), camera.name);
    if (it == kDriverView.end() || taken[it - kDriverView.begin()]) break;
    taken[it - kDriverView.begin()] = true;
    slots.push_back(static_cast<int>(it - kDriverView.begin()));
  }
  if (slots.size() == cameras.size()) return slots;
  slots.clear();
  for (size_t j = 0; j < cameras.size(); ++j) slots.push_back(j < kDriverView.size() ? j : -1);
  return slots;
}

cv::Size MosaicTileSize(const cv::Size& first_image_size, const MosaicOptions& options) {
  const double aspect = first_image_size.width > 0
                            ? static_cast<double>(first_image_size.height) / first_image_size.width
                            : 9.0 / 16.0;
  return {options.tile_width, std::max(1, static_cast<int>(std::lround(options.tile_width * aspect)))};
}

cv::Mat RenderCameraMosaic(const std::vector<CameraFrame>& cameras,
                           const std::vector<cv::Mat>& images,
                           const std::vector<v1::Detection>& detections,
                           const MosaicOptions& options) {
  const cv::Size tile_size =
      MosaicTileSize(images.empty() ? cv::Size() : images[0].size(), options);
  cv::Mat mosaic(tile_size.height * kRows, tile_size.width * kColumns, CV_8UC3, cv::Scalar(0, 0, 0));
  const std::vector<int> slots = MosaicSlots(cameras);
  for (size_t j = 0; j < cameras.size() && j < images.size(); ++j) {
    if (slots[j] < 0 || images[j].empty()) continue;
    const cv::Rect rect((slots[j] % kColumns) * tile_size.width,
                        (slots[j] / kColumns) * tile_size.height, tile_size.width,
                        tile_size.height);
    cv::Mat tile = mosaic(rect);
    cv::resize(images[j], tile, tile_size, 0, 0, cv::INTER_AREA);
    const cv::Point2d scale(static_cast<double>(tile_size.width) / images[j].cols,
                            static_cast<double>(tile_size.height) / images[j].rows);
    for (const v1::Detection& detection : detections) {
      DrawBox(cameras[j], detection.ego_box(), scale, tile);
    }
    cv::putText(tile, cameras[j].name, {6, 16}, cv::FONT_HERSHEY_SIMPLEX, 0.45,
                cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
  }
  return mosaic;
}

}  // namespace mambabev::client
