// mambabev-bench-preprocess: the cost of turning camera JPEGs into model input, on one thread.
//
// Prints JSON lines (see bench/bench_util.h), each with the median wall time and the median CPU
// time of the calling thread (robust on a shared machine), in milliseconds:
//   decode_resize   one 1600x900 camera JPEG (quality 90, two textures, see TexturedJpeg) -> the
//                   preset's content size, by mode:
//                     "full"            DecodeJpegRgb at full size + bilinear resize;
//                     "reduced"         DecodeJpegRgb with DCT scaling at 1/2, 1/4 or 1/8, then
//                                       resize if needed (what the preprocessor does);
//                     "opencv_reduced"  cv::imdecode with IMREAD_REDUCED_COLOR_* (the
//                                       preprocessor's decoder before jpeg_decoder.h), same resize;
//                     "entropy_only"    libjpeg's jpeg_read_coefficients: Huffman decoding alone,
//                                       no IDCT, upsampling or colour conversion: the floor no
//                                       decode scale goes below;
//   preprocess_frame  Preprocessor::Run on a six-camera frame (decode, resize, normalise, pad,
//                   projections), reduced_decode off and on.
// Usage: mambabev-bench-preprocess [--repeats=N] (default 15)
#include <chrono>
#include <ctime>

#include <cstdio>
#include <iostream>
#include <optional>

#include <jpeglib.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include "absl/flags/flag.h"
#include "base/command_line.h"
#include "bench/bench_util.h"
#include "model/core/camera_rig.h"
#include "model/core/config.h"
#include "server/core/frame_validator.h"
#include "server/core/jpeg_decoder.h"
#include "server/core/preprocessor.h"

ABSL_FLAG(int, repeats, 15, "timed runs per measurement (median); at least 1");

namespace mambabev::server {
namespace {

constexpr int kWidth = 1600;
constexpr int kHeight = 900;

double ThreadCpuMs() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) * 1e3 + static_cast<double>(t.tv_nsec) * 1e-6;
}

struct Timing {
  double wall_ms = 0.0;
  double cpu_ms = 0.0;
};

// One warm-up, then `repeats` runs; medians of wall and thread CPU time.
Timing Measure(const std::function<void()>& fn, int repeats) {
  fn();
  std::vector<double> wall, cpu;
  for (int i = 0; i < repeats; ++i) {
    const double c0 = ThreadCpuMs();
    const auto t0 = std::chrono::steady_clock::now();
    fn();
    const auto t1 = std::chrono::steady_clock::now();
    cpu.push_back(ThreadCpuMs() - c0);
    wall.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
  }
  std::sort(wall.begin(), wall.end());
  std::sort(cpu.begin(), cpu.end());
  return {wall[wall.size() / 2], cpu[cpu.size() / 2]};
}

// A textured camera-like image: gradients plus noise blurred by `blur_sigma` pixels. At quality
// 90, sigma 2.5 gives ~0.36 MB; sigma 1 (~0.9 MB) is a high-entropy case where Huffman decoding,
// which DCT scaling does not shrink, dominates.
std::string TexturedJpeg(int seed, double blur_sigma) {
  cv::Mat img(kHeight, kWidth, CV_8UC3);
  cv::theRNG().state = static_cast<uint64_t>(seed + 1);
  cv::randu(img, cv::Scalar::all(0), cv::Scalar::all(255));
  cv::GaussianBlur(img, img, cv::Size(0, 0), blur_sigma);
  for (int y = 0; y < kHeight; ++y) {
    auto* row = img.ptr<cv::Vec3b>(y);
    for (int x = 0; x < kWidth; ++x) {
      row[x][0] = static_cast<uint8_t>((row[x][0] + x / 8 + seed * 20) % 256);
      row[x][1] = static_cast<uint8_t>((row[x][1] + y / 4) % 256);
    }
  }
  std::vector<uint8_t> bytes;
  cv::imencode(".jpg", img, bytes, {cv::IMWRITE_JPEG_QUALITY, 90});
  return std::string(bytes.begin(), bytes.end());
}

FrameRequest SixCameraFrame(const std::vector<std::string>& jpegs) {
  FrameRequest frame;
  frame.session_id = "bench";
  const auto rig = NuScenesLikeRig();
  for (size_t i = 0; i < rig.size(); ++i) {
    CameraInput cam;
    cam.name = rig[i].name;
    cam.encoding = ImageEncoding::kJpeg;
    cam.data = jpegs[i];
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) cam.intrinsics[static_cast<size_t>(3 * r + c)] = rig[i].intrinsics[r][c];
    cam.cam_to_ego = rig[i].cam_to_ego;
    frame.cameras.push_back(std::move(cam));
  }
  return frame;
}

// Huffman-decodes every coefficient of `jpeg` and nothing else (libjpeg's default error handler:
// the bench's own JPEGs are valid).
void EntropyDecodeOnly(const std::string& jpeg) {
  jpeg_decompress_struct cinfo;
  jpeg_error_mgr error;
  cinfo.err = jpeg_std_error(&error);
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, reinterpret_cast<const unsigned char*>(jpeg.data()),
               static_cast<unsigned long>(jpeg.size()));
  jpeg_read_header(&cinfo, TRUE);
  (void)jpeg_read_coefficients(&cinfo);
  jpeg_finish_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
}

// One mode of decode_resize: decode `jpeg` the mode's way, then resize to `target` if needed.
std::function<void()> DecodeMode(const std::string& mode, const std::string& jpeg, int factor,
                                 const cv::Size& target, cv::Mat* decoded, cv::Mat* out) {
  if (mode == "entropy_only") return [&jpeg] { EntropyDecodeOnly(jpeg); };
  const auto resize = [target, decoded, out] {
    if (decoded->size() != target) {
      cv::resize(*decoded, *out, target, 0, 0, cv::INTER_LINEAR);
    } else {
      *out = *decoded;
    }
  };
  if (mode == "opencv_reduced") {
    const int flag = factor == 8 ? cv::IMREAD_REDUCED_COLOR_8
                     : factor == 4 ? cv::IMREAD_REDUCED_COLOR_4
                     : factor == 2 ? cv::IMREAD_REDUCED_COLOR_2
                                   : cv::IMREAD_COLOR;
    return [&jpeg, flag, decoded, resize] {
      *decoded = cv::imdecode(cv::Mat(1, static_cast<int>(jpeg.size()), CV_8U,
                                      const_cast<char*>(jpeg.data())),
                              flag);
      resize();
    };
  }
  const int scale = mode == "full" ? 1 : factor;
  return [&jpeg, scale, decoded, resize] {
    decoded->create((kHeight + scale - 1) / scale, (kWidth + scale - 1) / scale, CV_8UC3);
    DecodeJpegRgb(jpeg, scale, decoded->cols, decoded->rows, decoded->data, decoded->step[0])
        .IgnoreError();
    resize();
  };
}

void BenchDecode(const std::string& preset, const ModelConfig& config, const std::string& jpeg,
                 int repeats) {
  const cv::Size target(static_cast<int>(config.content_width), static_cast<int>(config.content_height));
  const int factor = ReducedDecodeFactor(kWidth, kHeight, target.width, target.height);
  for (const std::string mode : {"full", "reduced", "opencv_reduced", "entropy_only"}) {
    cv::Mat decoded, out;
    const Timing t = Measure(DecodeMode(mode, jpeg, factor, target, &decoded, &out), repeats);
    bench::Record("decode_resize")
        .Add("preset", preset)
        .Add("mode", mode)
        .Add("scale_denominator", mode == "full" || mode == "entropy_only" ? 1 : factor)
        .Add("source", "1600x900")
        .Add("target", std::to_string(target.width) + "x" + std::to_string(target.height))
        .Add("jpeg_bytes", static_cast<int64_t>(jpeg.size()))
        .Add("wall_ms", t.wall_ms)
        .Add("cpu_ms", t.cpu_ms)
        .Print();
  }
}

void BenchFrame(const std::string& preset, const ModelConfig& config, const FrameRequest& frame,
                int repeats) {
  for (const bool reduced : {false, true}) {
    PreprocessorOptions options = PreprocessorOptions::FromModelConfig(config);
    options.reduced_decode = reduced;
    const Preprocessor pre = Preprocessor::Create(options).value();
    const Timing t = Measure([&] { (void)pre.Run(frame).value(); }, repeats);
    bench::Record("preprocess_frame")
        .Add("preset", preset)
        .Add("cameras", static_cast<int64_t>(frame.cameras.size()))
        .Add("reduced_decode", reduced ? "on" : "off")
        .Add("wall_ms", t.wall_ms)
        .Add("cpu_ms", t.cpu_ms)
        .Print();
  }
}

int Main(int argc, char** argv) {
  const CommandSpec spec{"mambabev-bench-preprocess",
                         "  mambabev-bench-preprocess [--repeats=15]\n"
                         "JPEG decode and frame preprocessing times; one JSON object per line.\n",
                         FlagsDefinedIn(__FILE__),
                         {}};
  ParsedCommandLine parsed;
  if (const std::optional<int> exit_code =
          HandleCommandLine(spec, Arguments(argc, argv), std::cout, std::cerr, &parsed)) {
    return *exit_code;
  }
  const int repeats = std::max(1, absl::GetFlag(FLAGS_repeats));
  cv::setNumThreads(1);
  at::set_num_threads(1);
  for (const double sigma : {2.5, 1.0}) {
    std::vector<std::string> jpegs;
    for (int i = 0; i < 6; ++i) jpegs.push_back(TexturedJpeg(i, sigma));
    const FrameRequest frame = SixCameraFrame(jpegs);
    for (const std::string preset : {"tiny", "small"}) {
      const ModelConfig config = Preset(preset);
      BenchDecode(preset, config, jpegs[0], repeats);
      BenchFrame(preset, config, frame, repeats);
    }
  }
  return 0;
}

}  // namespace
}  // namespace mambabev::server

int main(int argc, char** argv) { return mambabev::server::Main(argc, argv); }
