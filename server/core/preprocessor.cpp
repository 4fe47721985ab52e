#include "server/core/preprocessor.h"

#include <algorithm>

#include <torch/torch.h>

#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/strings/str_cat.h"
#include "base/status_macros.h"
#include "model/core/ego_motion.h"
#include "server/core/image_header.h"
#include "server/core/jpeg_decoder.h"

namespace mambabev::server {

namespace {

struct DecodedImage {
  cv::Mat pixels;  // CV_8UC3
  bool bgr = false;  // channel order of pixels: RGB (JPEG, raw) or BGR (PNG through OpenCV)
  int source_width = 0;  // the full-size image the intrinsics belong to
  int source_height = 0;
};

// JPEG: libjpeg at 1/factor straight to RGB (jpeg_decoder.h); PNG: OpenCV, to BGR.
absl::Status DecodeEncoded(const CameraInput& camera, const ImageSize& size, int factor,
                           DecodedImage* out) {
  if (camera.encoding == ImageEncoding::kJpeg) {
    out->pixels.create((size.height + factor - 1) / factor, (size.width + factor - 1) / factor, CV_8UC3);
    return DecodeJpegRgb(camera.data, factor, out->pixels.cols, out->pixels.rows, out->pixels.data,
                         out->pixels.step[0]);
  }
  const cv::Mat bytes(1, static_cast<int>(camera.data.size()), CV_8U,
                      const_cast<char*>(camera.data.data()));
  try {
    out->pixels = cv::imdecode(bytes, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("image does not decode: ", e.what()));
  }
  if (out->pixels.empty()) return absl::InvalidArgumentError("image does not decode");
  if (out->pixels.cols != size.width || out->pixels.rows != size.height ||
      out->pixels.type() != CV_8UC3) {
    return absl::InvalidArgumentError(absl::StrCat("image decoded to ", out->pixels.cols, "x",
                                                   out->pixels.rows, "; its header says ",
                                                   size.width, "x", size.height));
  }
  out->bgr = true;
  return absl::OkStatus();
}

absl::StatusOr<DecodedImage> Decode(const CameraInput& camera, const std::string& field,
                                    const PreprocessorOptions& options) {
  DecodedImage out;
  if (camera.encoding == ImageEncoding::kRawRgb8) {
    // A read-only view: only read by resize / Normalise below.
    out.pixels = cv::Mat(camera.height, camera.width, CV_8UC3,
                         const_cast<char*>(camera.data.data()));
    out.source_width = camera.width;
    out.source_height = camera.height;
    return out;
  }
  const absl::StatusOr<ImageSize> header = ReadImageHeader(camera.encoding, camera.data);
  if (!header.ok()) return absl::InvalidArgumentError(absl::StrCat(field, ": ", header.status().message()));
  const int factor = camera.encoding == ImageEncoding::kJpeg && options.reduced_decode
                         ? ReducedDecodeFactor(header->width, header->height,
                                               options.content_width, options.content_height)
                         : 1;
  const absl::Status decoded = DecodeEncoded(camera, *header, factor, &out);
  if (!decoded.ok()) return absl::InvalidArgumentError(absl::StrCat(field, ": ", decoded.message()));
  out.source_width = header->width;
  out.source_height = header->height;
  return out;
}

// [K' 0; 0 1] * inv(cam_to_ego), K' = diag(sx, sy, 1) * K.
void WriteEgoToImage(const CameraInput& camera, double sx, double sy, float* out) {
  Mat4 k = Identity4();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      k[i][j] = camera.intrinsics[static_cast<size_t>(3 * i + j)] * (i == 0 ? sx : i == 1 ? sy : 1.0);
  const Mat4 m = Multiply(k, RigidInverse(PoseMatrix(camera.cam_to_ego)));
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) out[4 * i + j] = static_cast<float>(m[i][j]);
}

// Zeroes the padding of one [image_height, image_width] plane around its top-left content.
void ZeroPadding(const PreprocessorOptions& o, float* plane) {
  const size_t pad_columns = static_cast<size_t>(o.image_width - o.content_width);
  for (int y = 0; pad_columns > 0 && y < o.content_height; ++y) {
    std::fill_n(plane + static_cast<size_t>(y) * o.image_width + o.content_width, pad_columns, 0.0f);
  }
  std::fill(plane + static_cast<size_t>(o.content_height) * o.image_width,
            plane + static_cast<size_t>(o.image_height) * o.image_width, 0.0f);
}

// Writes `pixels` (CV_8UC3 at the content size, BGR when pixels_bgr) into the content rows of the
// three [image_height, image_width] planes in the output channel order: (v - mean[c]) / std[c],
// computed as v * (1 / std[c]) - mean[c] / std[c]. One pass over the pixels (a split into
// channels and a conversion per channel took three times as long).
void Normalise(const cv::Mat& pixels, bool pixels_bgr, const PreprocessorOptions& o, float* planes) {
  const size_t plane_floats = static_cast<size_t>(o.image_height) * o.image_width;
  const bool swap = pixels_bgr != o.bgr;
  const int s0 = swap ? 2 : 0, s1 = 1, s2 = swap ? 0 : 2;  // source channel of output 0, 1, 2
  const float k0 = 1.0f / o.std[0], k1 = 1.0f / o.std[1], k2 = 1.0f / o.std[2];
  const float b0 = -o.mean[0] * k0, b1 = -o.mean[1] * k1, b2 = -o.mean[2] * k2;
  for (int y = 0; y < pixels.rows; ++y) {
    const uint8_t* in = pixels.ptr<uint8_t>(y);
    float* out0 = planes + static_cast<size_t>(y) * o.image_width;
    float* out1 = out0 + plane_floats;
    float* out2 = out1 + plane_floats;
    for (int x = 0; x < pixels.cols; ++x) {
      const uint8_t* px = in + 3 * x;
      out0[x] = static_cast<float>(px[s0]) * k0 + b0;
      out1[x] = static_cast<float>(px[s1]) * k1 + b1;
      out2[x] = static_cast<float>(px[s2]) * k2 + b2;
    }
  }
}

}  // namespace

int ReducedDecodeFactor(int source_width, int source_height, int target_width, int target_height) {
  for (int factor : {8, 4, 2}) {
    if (static_cast<int64_t>(target_width) * factor <= source_width &&
        static_cast<int64_t>(target_height) * factor <= source_height) {
      return factor;
    }
  }
  return 1;
}

absl::StatusOr<int> SetOpenCvThreads(int threads) {
  if (threads < 0) {
    return absl::InvalidArgumentError(absl::StrCat("OpenCV threads must be non-negative; was ", threads));
  }
  // OpenCV reads 0 as "run everything sequentially" (as 1 does) and a negative count as its
  // default.
  cv::setNumThreads(threads == 0 ? -1 : threads);
  return cv::getNumThreads();
}

PreprocessorOptions PreprocessorOptions::FromModelConfig(const ModelConfig& config) {
  PreprocessorOptions o;
  o.content_width = static_cast<int>(config.content_width);
  o.content_height = static_cast<int>(config.content_height);
  o.image_width = static_cast<int>(config.image_width);
  o.image_height = static_cast<int>(config.image_height);
  o.mean = config.image_mean;
  o.std = config.image_std;
  o.bgr = config.image_bgr;
  return o;
}

absl::StatusOr<Preprocessor> Preprocessor::Create(const PreprocessorOptions& options) {
  if (options.content_width <= 0 || options.content_height <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("content_width and content_height must be "
                                                   "positive; were ", options.content_width,
                                                   " and ", options.content_height));
  }
  if (options.image_width < options.content_width || options.image_height < options.content_height) {
    return absl::InvalidArgumentError(absl::StrCat(
        "image_width x image_height must hold the content ", options.content_width, "x",
        options.content_height, "; was ", options.image_width, "x", options.image_height));
  }
  for (int c = 0; c < 3; ++c) {
    if (!(options.std[static_cast<size_t>(c)] > 0.0f)) {
      return absl::InvalidArgumentError(
          absl::StrCat("std[", c, "] must be positive; was ", options.std[static_cast<size_t>(c)]));
    }
  }
  return Preprocessor(options);
}

absl::StatusOr<PreprocessedFrame> Preprocessor::Run(const FrameRequest& frame) const {
  const int64_t n = static_cast<int64_t>(frame.cameras.size());
  PreprocessedFrame out;
  // Every element is written: the content by RunCamera, the padding by ZeroPadding (zeroing
  // the whole tensor first would write a tiny frame's 28 MB twice).
  out.images = torch::empty({n, 3, options_.image_height, options_.image_width});
  out.ego2img = torch::zeros({n, 4, 4});
  const int64_t image_stride = 3 * options_.image_height * options_.image_width;
  for (int64_t i = 0; i < n; ++i) {
    MAMBABEV_RETURN_IF_ERROR(RunCamera(
        frame.cameras[static_cast<size_t>(i)], static_cast<size_t>(i),
        out.images.data_ptr<float>() + i * image_stride, out.ego2img.data_ptr<float>() + i * 16));
  }
  return out;
}

absl::Status Preprocessor::RunCamera(const CameraInput& camera, size_t index, float* image_planes,
                                     float* ego2img) const {
  const std::string field = absl::StrCat("cameras[", index, "].data");
  MAMBABEV_ASSIGN_OR_RETURN(DecodedImage decoded, Decode(camera, field, options_));
  const cv::Size content(options_.content_width, options_.content_height);
  cv::Mat resized = decoded.pixels;
  if (resized.size() != content) cv::resize(decoded.pixels, resized, content, 0, 0, cv::INTER_LINEAR);
  Normalise(resized, decoded.bgr, options_, image_planes);
  const size_t plane_floats = static_cast<size_t>(options_.image_height) * options_.image_width;
  for (int c = 0; c < 3; ++c) ZeroPadding(options_, image_planes + static_cast<size_t>(c) * plane_floats);
  WriteEgoToImage(camera, static_cast<double>(options_.content_width) / decoded.source_width,
                  static_cast<double>(options_.content_height) / decoded.source_height, ego2img);
  return absl::OkStatus();
}

}  // namespace mambabev::server
