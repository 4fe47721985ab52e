// Writes the frame fuzzer's seed corpus: well-formed six-camera frames for the small preset
// (client/synthetic_frame.h) with their images as raw RGB, JPEG and PNG, a few timestamps each.
// Usage: make_frame_seeds OUT_DIR
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "client/synthetic_frame.h"
#include "server/grpc/convert.h"
#include "tests/fuzz/frame_fuzz_target.h"

namespace {

// Re-encodes every raw camera image of `frame` as `extension` (".jpg" or ".png").
void Encode(mambabev::v1::Frame* frame, const std::string& extension) {
  for (mambabev::v1::Camera& camera : *frame->mutable_cameras()) {
    cv::Mat rgb(camera.height(), camera.width(), CV_8UC3, camera.mutable_data()->data());
    cv::Mat bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    std::vector<uchar> bytes;
    cv::imencode(extension, bgr, bytes);
    camera.set_data(std::string(bytes.begin(), bytes.end()));
    camera.set_encoding(extension == ".jpg" ? mambabev::v1::IMAGE_ENCODING_JPEG
                                            : mambabev::v1::IMAGE_ENCODING_PNG);
    camera.clear_width();
    camera.clear_height();
  }
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: make_frame_seeds OUT_DIR\n");
    return 2;
  }
  const mambabev::ModelConfig config = mambabev::fuzz::FuzzModelConfig();
  const std::vector<std::string> names = mambabev::fuzz::FuzzValidatorOptions(config).camera_names;
  const mambabev::v1::ModelInfo model = mambabev::server::ModelInfoToProto(
      mambabev::server::MakeModelInfo(config, names, "fuzz"), 1);
  int written = 0;
  for (const char* encoding : {"raw", ".jpg", ".png"}) {
    for (int i = 0; i < 2; ++i) {
      mambabev::client::SyntheticFrameOptions o;
      o.session_id = "seed";
      o.timestamp_us = 1'000'000 + 500'000 * i;
      o.start_of_scene = i == 0;
      o.seed = static_cast<uint32_t>(i);
      mambabev::v1::Frame frame = mambabev::client::SyntheticFrame(model, o);
      if (std::string(encoding) != "raw") Encode(&frame, encoding);
      const std::string path = std::string(argv[1]) + "/seed-" + std::to_string(written++);
      std::ofstream(path, std::ios::binary) << frame.SerializeAsString();
    }
  }
  std::printf("%d seeds in %s\n", written, argv[1]);
  return 0;
}
