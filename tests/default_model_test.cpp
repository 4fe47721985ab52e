// The built-in trained model end to end: build/bin/mambabev-server started without a model flag
// serves model/default (trained weights, not random), and `mambabev-client stream` of a synthetic
// scene it never saw (another seed than its training scenes) yields detections that the
// project's nuScenes evaluation scores far above random weights, which score 0.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <memory>
#include <sstream>
#include <string>

#include <sys/wait.h>

#include "absl/time/clock.h"
#include "model/core/weights.h"
#include "scene/scene_io.h"
#include "server/core/model_loader.h"
#include "tests/server_process.h"
#include "tests/test_server.h"
#include "tools/eval/detection_eval.h"
#include "tools/eval/detection_input.h"
#include "tools/synth/synth_cli.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

TEST(DefaultModelTest, ServerWithoutModelFlagsDetectsTheObjectsOfAnUnseenScene) {
  const fs::path dir =
      fs::temp_directory_path() / ("default_model_test_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string scene_dir = (dir / "scene").string();
  std::ostringstream synth_out, synth_err;
  // Seed 101 is the first held-out seed of docs/results.md; the model trained on seed 1.
  ASSERT_EQ(RunSynthCommand({"synth", "--out=" + scene_dir, "--frames=12", "--seed=101",
                             "--width=224", "--height=126"},
                            synth_out, synth_err),
            0)
      << synth_err.str();

  testing::ServerProcess server;
  const int port = server.Start({"--metrics_listen=", "--threads=2", "--preprocess_threads=1",
                                 "--max_session_fps=0"});
  ASSERT_GT(port, 0) << server.log();
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port);
  ASSERT_TRUE(testing::AwaitServing(*client)) << "never SERVING";
  const v1::ModelInfo info = client->GetModelInfo().value();
  EXPECT_EQ(info.preset(), "small-stride8-bev50");
  EXPECT_FALSE(info.random_weights());
  EXPECT_EQ(info.weights_id(),
            FileSha256(server::DefaultModelDir() + "/model.safetensors"));

  const std::string out = (dir / "run").string();
  const std::string command = std::string(MAMBABEV_CLIENT_BINARY) +
                              " stream --server=127.0.0.1:" + std::to_string(port) +
                              " --scene=" + scene_dir + " --out=" + out + " > /dev/null";
  ASSERT_EQ(std::system(command.c_str()), 0) << command;

  const Scene scene = ReadScene(scene_dir).value();
  absl::StatusOr<std::vector<DetectionSample>> gt = DetectionGroundTruth({scene});
  ASSERT_TRUE(gt.ok()) << gt.status();
  absl::StatusOr<Submission> submission = ReadSubmission(out + "/submission.json", 500);
  ASSERT_TRUE(submission.ok()) << submission.status();
  absl::StatusOr<std::vector<DetectionSample>> joined =
      JoinDetections(*std::move(gt), *std::move(submission), "submission.json");
  ASSERT_TRUE(joined.ok()) << joined.status();
  const DetectionMetrics metrics = EvaluateDetection(*std::move(joined));
  // This scene, on this machine: NDS 0.208, mAP 0.153, car AP 0.456, mASE 0.374 (docs/results.md
  // has the 4 held-out scenes); the previous default model (6800 float32 steps, a queue with one
  // frame left out) scored 0.173, 0.109, 0.429, 0.542, which fails the NDS, mAP and mASE bounds;
  // random weights score 0 on the first three, 1 on the last.
  const double car_ap = metrics.mean_dist_aps[DetectionClassIndex("car")];
  std::printf("default model on an unseen scene: NDS %.4f mAP %.4f car AP %.4f mASE %.3f\n",
              metrics.nd_score, metrics.mean_ap, car_ap, metrics.tp_errors[kScaleErr]);
  EXPECT_GT(metrics.nd_score, 0.18);
  EXPECT_GT(metrics.mean_ap, 0.125);
  EXPECT_GT(car_ap, 0.4);
  EXPECT_LT(metrics.tp_errors[kScaleErr], 0.45);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mambabev
