#include "server/core/model_loader.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "model/core/camera_rig.h"
#include "model/core/weights.h"
#include "server/core/batcher.h"
#include "server/core/mambabev_inference_model.h"
#include "server/core/model_info.h"

namespace mambabev::server {
namespace {

std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() / (name + std::to_string(::getpid()))).string();
}

TEST(ModelLoaderTest, BadPresetConfigAndWeightsAreReportedWithTheRightCode) {
  ModelLoaderOptions o;
  o.preset = "huge";
  const absl::Status preset = LoadModel(o).status();
  EXPECT_EQ(preset.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(preset.message().find("preset must be one of"), std::string::npos) << preset.message();

  o = ModelLoaderOptions{};
  o.config_path = TempPath("cfg") + ".json";
  std::ofstream(o.config_path) << R"({"preset": "small", "bev_h": 0})";
  EXPECT_EQ(LoadModel(o).status().message(), o.config_path + ": bev_h must be positive; was 0");
  std::remove(o.config_path.c_str());
  EXPECT_EQ(LoadModel(o).status().code(), absl::StatusCode::kNotFound);

  // Weights of another module: strict loading names what is missing and unexpected.
  o = ModelLoaderOptions{};
  o.weights_path = TempPath("linear") + ".safetensors";
  SaveModule(*torch::nn::Linear(2, 3), o.weights_path);
  const absl::Status weights = LoadModel(o).status();
  std::remove(o.weights_path.c_str());
  EXPECT_EQ(weights.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(weights.message().find("unexpected: weight"), std::string::npos) << weights.message();
  EXPECT_NE(weights.message().find("missing: img_backbone."), std::string::npos);
}

// The real small preset end to end through the batcher: random weights saved and reloaded
// (identity = the file's SHA-256), two frames of one session, the second with history.
TEST(ModelLoaderTest, ModelDirectoryLoadsItsConfigAndWeights) {
  // The built-in trained model (model/default): its config and strictly loaded weights.
  ModelLoaderOptions o;
  o.model_dir = DefaultModelDir();
  o.preset = "tiny";  // ignored with a model directory
  absl::StatusOr<LoadedModel> loaded = LoadModel(o);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->config.name, "small");
  EXPECT_EQ(loaded->weights_identity, FileSha256(DefaultModelDir() + "/model.safetensors"));

  o.model_dir = TempPath("no_model");
  const absl::Status missing = LoadModel(o).status();
  EXPECT_EQ(missing.code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(missing.message(), "config file " + o.model_dir + "/config.json cannot be read");
}

TEST(ModelLoaderTest, SmallPresetServesFramesThroughTheBatcher) {
  ModelLoaderOptions o;
  o.seed = 7;
  LoadedModel random = LoadModel(o).value();
  EXPECT_EQ(random.weights_identity, "random-init:seed=7");
  o.weights_path = TempPath("small") + ".safetensors";
  SaveModule(*random.network, o.weights_path);
  LoadedModel loaded = LoadModel(o).value();
  EXPECT_EQ(loaded.weights_identity, FileSha256(o.weights_path));
  std::remove(o.weights_path.c_str());

  const ModelConfig config = loaded.config;
  const ModelInfo info = MakeModelInfo(config, NuScenesCameraNames(), loaded.weights_identity);
  EXPECT_EQ(info.preset, "small");
  EXPECT_EQ(info.bev_state_bytes_fp32, 20 * 20 * 64 * 4);
  EXPECT_EQ(info.class_names.size(), 10u);

  SessionStoreOptions so;
  so.bev_elements = config.bev_h * config.bev_w * config.embed_dims;
  so.reap_interval_us = 0;
  auto store = SessionStore::Create(so).value();
  FrameValidatorOptions vo;
  vo.max_detections = static_cast<int>(config.max_detections);
  auto model = MambaBevInferenceModel::Create(std::move(loaded), {1, "cpu"}).value();
  auto batcher = Batcher::Create(BatcherOptions{}, FrameValidator::Create(vo).value(),
                                 Preprocessor::Create(PreprocessorOptions::FromModelConfig(config)).value(),
                                 std::move(model), store.get())
                     .value();

  // Six raw RGB cameras of the nuScenes-like rig, already at the content size (224x126).
  const auto rig = NuScenesLikeRig();
  const double scale = static_cast<double>(config.content_width) / 1600.0;
  auto frame = [&](int64_t t, bool start) {
    FrameRequest f;
    f.session_id = "scene";
    f.timestamp_us = t;
    f.start_of_scene = start;
    f.ego_pose.translation = {static_cast<double>(t) * 1e-6, 0.0, 0.0};
    for (size_t i = 0; i < rig.size(); ++i) {
      CameraInput cam;
      cam.name = rig[i].name;
      cam.encoding = ImageEncoding::kRawRgb8;
      cam.width = static_cast<int>(config.content_width);
      cam.height = static_cast<int>(config.content_height);
      cam.data.assign(static_cast<size_t>(cam.width * cam.height * 3), static_cast<char>(40 * i + 20));
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 3; ++c)
          cam.intrinsics[static_cast<size_t>(3 * r + c)] = rig[i].intrinsics[r][c] * (r < 2 ? scale : 1.0);
      cam.cam_to_ego = rig[i].cam_to_ego;
      f.cameras.push_back(std::move(cam));
    }
    return f;
  };
  std::vector<absl::StatusOr<FrameResult>> results;
  absl::Mutex mu;
  auto done = [&](absl::StatusOr<FrameResult> r) {
    absl::MutexLock lock(&mu);
    results.push_back(std::move(r));
  };
  ASSERT_TRUE(batcher->Submit(frame(1'000'000, true), done).ok());
  ASSERT_TRUE(batcher->Submit(frame(1'500'000, false), done).ok());
  ASSERT_TRUE(batcher->Drain(absl::InfiniteFuture()));
  ASSERT_EQ(results.size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    ASSERT_TRUE(results[i].ok()) << results[i].status();
    EXPECT_EQ(results[i]->frame_index, static_cast<int64_t>(i));
    EXPECT_EQ(results[i]->used_history, i == 1);
    EXPECT_LE(results[i]->detections.size(), 100u);
    ASSERT_FALSE(results[i]->detections.empty());
    EXPECT_GE(results[i]->detections.front().score, results[i]->detections.back().score);
  }
  const SessionInfo s = store->Describe("", "scene").value();
  EXPECT_EQ(s.frames_processed, 2);
  EXPECT_EQ(s.state_bytes, 20 * 20 * 64 * 4);
}

}  // namespace
}  // namespace mambabev::server
