// Six-camera mosaic of one frame with the detections' 3-D boxes projected into every camera.
//
// Layout: 3 x 2 tiles, nuScenes' driver's view (top: FRONT_LEFT FRONT FRONT_RIGHT, bottom:
// BACK_LEFT BACK BACK_RIGHT) when the cameras carry those six names, else the cameras in order
// (at most six). Each tile is its image resized to options.tile_width (height kept in the first
// image's aspect). A box's 12 edges go through the camera's calibration (ego -> camera by the
// inverse of camera_to_ego, then K); the part of an edge behind the camera (depth below
// kNearPlaneM) is clipped off, and the projected centre of a box in front of the camera gets a
// filled dot.
//
// Threading: pure functions.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "mambabev/v1/mambabev.pb.h"
#include "scene/scene.h"

namespace mambabev::client {

inline constexpr double kNearPlaneM = 0.1;

struct MosaicOptions {
  int tile_width = 480;
};

// Pixel of an ego-frame point in the camera's image as stored (its width x height), or nullopt
// when the point lies closer than kNearPlaneM in front of the camera (or behind it).
std::optional<cv::Point2d> ProjectToImage(const CameraFrame& camera, const Vec3& point_ego);

// The tile index (0..5, row-major) of each camera.
std::vector<int> MosaicSlots(const std::vector<CameraFrame>& cameras);
// The tile size for cameras whose first image is `first_image_size`.
cv::Size MosaicTileSize(const cv::Size& first_image_size, const MosaicOptions& options);

// `images[j]` (BGR, any size) is camera j's image. The mosaic is 3 tiles wide, 2 high.
cv::Mat RenderCameraMosaic(const std::vector<CameraFrame>& cameras,
                           const std::vector<cv::Mat>& images,
                           const std::vector<v1::Detection>& detections,
                           const MosaicOptions& options = {});

}  // namespace mambabev::client
