// Turns a validated frame's camera images into the model's input: decode (JPEG via libjpeg, see
// jpeg_decoder.h; PNG via OpenCV; or raw RGB8), resize to the model's content size, channel order, normalise, pad; and the
// matching ego -> pixel projections.
//
// Per camera, with a source image of W x H pixels and a content size of w x h:
//   1. JPEG: decoded straight at 1/8, 1/4 or 1/2 scale (libjpeg DCT scaling) when w * f <= W and
//      h * f <= H for the largest such f; PNG and raw images are decoded at full size. Then
//      resized (bilinear) to exactly w x h.
//   2. Channels RGB, or BGR when options.bgr; out = (pixel - mean[c]) / std[c], float32.
//   3. Placed at the top-left of an image_height x image_width tensor; padding is 0.
//   4. K is scaled by sx = w / W (fx, skew, cx) and sy = h / H (fy, cy);
//      ego2img = [K' 0; 0 1] * inv(cam_to_ego), a 4 x 4 matrix (ego metres -> resized pixels).
//
// Threading: immutable after Create; Run() may be called from many threads at once (each call
// uses its own buffers). Run() is CPU-heavy: call it on the preprocessing pool. Its resize runs
// on the calling thread once SetOpenCvThreads(1) has been called, otherwise partly on OpenCV's
// own pool.
#pragma once

#include <ATen/core/Tensor.h>

#include <array>
#include <cstdint>

#include "absl/status/statusor.h"
#include "model/core/config.h"
#include "server/core/frame.h"

namespace mambabev::server {

struct PreprocessorOptions {
  // Size of the resized image content (pixels); must be positive and fit in the padded size.
  int content_width = 800;
  int content_height = 450;
  // Size of the padded tensor the model sees (pixels); must be positive.
  int image_width = 800;
  int image_height = 480;
  // Per-channel normalisation in the output channel order; std must be positive.
  std::array<float, 3> mean = {123.675f, 116.28f, 103.53f};
  std::array<float, 3> std = {58.395f, 57.12f, 57.375f};
  // Output channel order BGR instead of RGB.
  bool bgr = false;
  // Decode JPEGs at a reduced scale where the ratio allows (see the file comment). false: always
  // decode at full size and resize (slower; for comparison).
  bool reduced_decode = true;

  // The model's content size, padded size, normalisation and channel order.
  static PreprocessorOptions FromModelConfig(const ModelConfig& config);
};

// One frame, ready to be stacked into a batch.
struct PreprocessedFrame {
  at::Tensor images;   // [Ncam, 3, image_height, image_width] float32, CPU
  at::Tensor ego2img;  // [Ncam, 4, 4] float32, CPU
};

class Preprocessor {
 public:
  // INVALID_ARGUMENT naming the first invalid option.
  static absl::StatusOr<Preprocessor> Create(const PreprocessorOptions& options);

  // `frame` must have passed FrameValidator. INVALID_ARGUMENT naming cameras[i].data when an
  // image does not decode, or decodes to another size than its header or width/height said.
  absl::StatusOr<PreprocessedFrame> Run(const FrameRequest& frame) const;

  const PreprocessorOptions& options() const { return options_; }

 private:
  explicit Preprocessor(const PreprocessorOptions& options) : options_(options) {}
  absl::Status RunCamera(const CameraInput& camera, size_t index, float* image_planes,
                         float* ego2img) const;

  PreprocessorOptions options_;
};

// The decode scale chosen for a W x H JPEG and a w x h target: 8, 4, 2 or 1 (see the file comment).
int ReducedDecodeFactor(int source_width, int source_height, int target_width, int target_height);

// Bounds OpenCV's own thread pool (TBB in Debian's build), on which cv::resize runs its parallel
// loops beside the inference worker's OpenMP pool. `threads` 1: every OpenCV call runs on its
// calling thread (a preprocessing thread), so the preprocessing pool's threads are the only ones
// decoding and resizing; N > 1: up to N threads per call; 0: OpenCV's default (one per core).
// Process-wide; call before the first frame. Returns the thread count OpenCV then reports
// (cv::getNumThreads()). INVALID_ARGUMENT for a negative count.
absl::StatusOr<int> SetOpenCvThreads(int threads);

}  // namespace mambabev::server
