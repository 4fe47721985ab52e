#include "server/core/model_loader.h"

#include <gtest/gtest.h>

#include "absl/strings/match.h"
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
  EXPECT_EQ(loaded->config.name, "small-stride8-bev50");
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

// --dtype: the same weights served in bfloat16 give float32 BEV maps close to float32 serving's
// (the session store's contract); float16 off CUDA and unknown names are refused.
TEST(MambaBevInferenceModel, ServesInReducedPrecisionAndRefusesWhatCannotRun) {
  ModelLoaderOptions o;
  o.preset = "small";
  o.seed = 3;
  const ModelConfig config = LoadModel(o).value().config;
  auto full = MambaBevInferenceModel::Create(LoadModel(o).value(), {1, "cpu", "float32"}).value();
  auto reduced = MambaBevInferenceModel::Create(LoadModel(o).value(), {1, "cpu", "bfloat16"}).value();

  torch::manual_seed(11);
  ModelSample sample;
  sample.session_id = "scene";
  sample.images = torch::randn({config.num_cameras, 3, config.image_height, config.image_width});
  sample.ego2img = torch::eye(4).expand({config.num_cameras, 4, 4}).clone();
  sample.prev_bev = torch::randn({config.bev_h * config.bev_w, config.embed_dims});
  const ModelResult want = full->Run({sample}).value()[0];
  const ModelResult got = reduced->Run({sample}).value()[0];
  EXPECT_EQ(got.bev.scalar_type(), torch::kFloat32);
  EXPECT_EQ(got.detections.boxes.scalar_type(), torch::kFloat32);
  EXPECT_EQ(got.detections.boxes.size(0), want.detections.boxes.size(0));
  const double relative = ((got.bev - want.bev).norm() / want.bev.norm()).item<double>();
  EXPECT_LT(relative, 0.012);  // measured 0.0070
  EXPECT_GT(relative, 0.0);  // it did run in bfloat16

  const absl::StatusOr<std::unique_ptr<MambaBevInferenceModel>> half =
      MambaBevInferenceModel::Create(LoadModel(o).value(), {1, "cpu", "float16"});
  EXPECT_EQ(half.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(half.status().message().find("float16 needs a CUDA device"), std::string::npos)
      << half.status();
  const absl::StatusOr<std::unique_ptr<MambaBevInferenceModel>> unknown =
      MambaBevInferenceModel::Create(LoadModel(o).value(), {1, "cpu", "float64"});
  EXPECT_EQ(unknown.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(unknown.status().message().find("\"float64\" is not one of"), std::string::npos)
      << unknown.status();
}

// The fused scan is a CPU kernel: a model configured for it is refused on CUDA at creation,
// before the device is even looked for (so this runs without a GPU); "auto" is not.
TEST(MambaBevInferenceModel, RefusesTheFusedScanOffTheCpu) {
  ModelLoaderOptions o;
  o.config_path = TempPath("fused_scan") + ".json";
  std::ofstream(o.config_path) << R"({"preset": "small", "mamba": {"scan": "fused"}})";
  absl::StatusOr<LoadedModel> fused = LoadModel(o);
  std::remove(o.config_path.c_str());
  ASSERT_TRUE(fused.ok()) << fused.status();
  const absl::Status refused = MambaBevInferenceModel::Create(*std::move(fused), {1, "cuda"}).status();
  EXPECT_EQ(refused.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(refused.message(),
            "mamba.scan: \"fused\" is a CPU kernel and cannot run on cuda; \"auto\" runs it on a "
            "CPU and the chunked scan elsewhere");
  o = ModelLoaderOptions{};  // the small preset: "auto"
  ASSERT_EQ(LoadModel(o)->config.mamba.scan, ScanPath::kAuto);
  EXPECT_NE(MambaBevInferenceModel::Create(LoadModel(o).value(), {1, "cuda"}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// --state_location: on a GPU "device" keeps the maps where the network ran and "host" keeps them
// in CPU memory; on the CPU both are CPU memory and serve the same results.
TEST(MambaBevInferenceModel, StateLocationPlacesTheKeptMapsAndChangesNoResult) {
  const torch::Device gpu("cuda:1");
  EXPECT_EQ(StateDevice(StateLocation::kHost, gpu), torch::Device(torch::kCPU));
  EXPECT_EQ(StateDevice(StateLocation::kDevice, gpu), gpu);
  EXPECT_EQ(StateDevice(StateLocation::kDevice, torch::Device(torch::kCPU)), torch::Device(torch::kCPU));
  EXPECT_EQ(StateLocationFromName("host"), StateLocation::kHost);
  EXPECT_EQ(StateLocationFromName("device"), StateLocation::kDevice);
  EXPECT_EQ(StateLocationFromName("gpu"), std::nullopt);

  ModelLoaderOptions o;
  o.preset = "small";
  o.seed = 3;
  const ModelConfig config = LoadModel(o).value().config;
  MambaBevModelOptions device_options{1, "cpu", "float32"};
  MambaBevModelOptions host_options = device_options;
  host_options.state_location = StateLocation::kHost;
  auto on_device = MambaBevInferenceModel::Create(LoadModel(o).value(), device_options).value();
  auto on_host = MambaBevInferenceModel::Create(LoadModel(o).value(), host_options).value();
  EXPECT_EQ(on_device->state_location(), StateLocation::kDevice);
  EXPECT_EQ(on_host->state_location(), StateLocation::kHost);
  EXPECT_TRUE(on_device->state_in_host_memory());  // the model's device is the CPU
  EXPECT_TRUE(on_host->state_in_host_memory());

  torch::manual_seed(5);
  ModelSample sample;
  sample.images = torch::randn({config.num_cameras, 3, config.image_height, config.image_width});
  sample.ego2img = torch::eye(4).expand({config.num_cameras, 4, 4}).clone();
  ModelResult a = on_device->Run({sample}).value()[0];
  ModelResult b = on_host->Run({sample}).value()[0];
  ASSERT_TRUE(torch::equal(a.bev, b.bev));
  // The second frame runs on the kept map.
  sample.prev_bev = a.bev;
  const ModelResult a2 = on_device->Run({sample}).value()[0];
  sample.prev_bev = b.bev;
  const ModelResult b2 = on_host->Run({sample}).value()[0];
  EXPECT_TRUE(b2.bev.device().is_cpu());
  EXPECT_TRUE(torch::equal(a2.bev, b2.bev));
  EXPECT_TRUE(torch::equal(a2.detections.boxes, b2.detections.boxes));
  EXPECT_FALSE(torch::equal(a2.bev, a.bev));  // history changed the map
}

// A LibTorch error in the forward pass fails the batch INTERNAL with LibTorch's message and
// without its backtrace (the message reaches clients and the log).
TEST(MambaBevInferenceModel, AForwardFailureIsInternalWithoutLibTorchsBacktrace) {
  ModelLoaderOptions o;
  o.preset = "small";
  const ModelConfig config = LoadModel(o).value().config;
  auto model = MambaBevInferenceModel::Create(LoadModel(o).value(), {1, "cpu"}).value();
  ModelSample sample;
  sample.images = torch::zeros({config.num_cameras, 3, config.image_height, config.image_width});
  sample.ego2img = torch::eye(4).expand({config.num_cameras + 1, 4, 4}).clone();  // one too many
  const absl::StatusOr<std::vector<ModelResult>> failed = model->Run({sample});
  ASSERT_EQ(failed.status().code(), absl::StatusCode::kInternal);
  EXPECT_TRUE(absl::StartsWith(failed.status().message(), "model forward failed: "))
      << failed.status();
  EXPECT_EQ(failed.status().message().find("Exception raised from"), absl::string_view::npos)
      << failed.status();
}

}  // namespace
}  // namespace mambabev::server
