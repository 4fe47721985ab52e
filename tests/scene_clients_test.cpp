// mambabev-client stream and mambabev-loadgen as subprocesses against build/bin/mambabev-server
// (small-e2e preset, random weights) on a synthetic scene made by the scene tools.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <sys/wait.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "absl/strings/str_split.h"
#include "tests/server_process.h"
#include "tests/test_server.h"
#include "tools/eval/e2e_predictions.h"
#include "tools/scene/json_cursor.h"
#include "tools/scene/scene_io.h"
#include "tools/synth/synth_cli.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

struct Output {
  int exit_code = -1;
  std::string stdout_text;
};

// Runs `command` through the shell; stdout is returned, stderr passes through to the test's.
Output RunCommand(const std::string& command) {
  Output out;
  FILE* pipe = popen(command.c_str(), "r");
  if (pipe == nullptr) return out;
  char buffer[4096];
  size_t n;
  while ((n = fread(buffer, 1, sizeof(buffer), pipe)) > 0) out.stdout_text.append(buffer, n);
  const int status = pclose(pipe);
  out.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

std::vector<std::string> Lines(const std::string& text) {
  return absl::StrSplit(text, '\n', absl::SkipEmpty());
}

class SceneClientsTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(fs::temp_directory_path() /
                        ("scene_clients_test_" + std::to_string(::getpid())));
    fs::create_directories(*dir_);
    std::ostringstream out, err;
    synth_exit_ = RunSynthCommand({"synth", "--out=" + SceneDir(), "--frames=3", "--seed=7",
                                   "--width=224", "--height=126", "--objects=10"},
                                  out, err);
    server_ = new testing::ServerProcess();
    // small-e2e: the small network with the motion and planning heads.
    port_ = server_->Start({"--metrics_listen=", "--preset=small-e2e", "--threads=1",
                            "--preprocess_threads=1", "--max_session_fps=0"});
    if (port_ > 0) {
      std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port_);
      const absl::Time deadline = absl::Now() + absl::Seconds(60);
      while (absl::Now() < deadline) {
        absl::StatusOr<bool> health = client->CheckHealth();
        if (health.ok() && *health) {
          serving_ = true;
          break;
        }
        absl::SleepFor(absl::Milliseconds(100));
      }
    }
  }
  static void TearDownTestSuite() {
    delete server_;
    fs::remove_all(*dir_);
    delete dir_;
  }
  void SetUp() override {
    ASSERT_EQ(synth_exit_, 0);
    ASSERT_GT(port_, 0) << server_->log();
    ASSERT_TRUE(serving_) << "never SERVING";
  }

  static std::string SceneDir() { return (*dir_ / "scene").string(); }
  static std::string Server() { return "--server=127.0.0.1:" + std::to_string(port_); }

  static fs::path* dir_;
  static int synth_exit_;
  static testing::ServerProcess* server_;
  static int port_;
  static bool serving_;
};

fs::path* SceneClientsTest::dir_ = nullptr;
int SceneClientsTest::synth_exit_ = -1;
testing::ServerProcess* SceneClientsTest::server_ = nullptr;
int SceneClientsTest::port_ = 0;
bool SceneClientsTest::serving_ = false;

TEST_F(SceneClientsTest, StreamWritesResultsSubmissionPicturesAndVideo) {
  const Scene scene = ReadScene(SceneDir()).value();
  ASSERT_EQ(scene.frames.size(), 3u);
  const fs::path out = *dir_ / "stream-out";
  const Output run = RunCommand(std::string(MAMBABEV_CLIENT_BINARY) + " stream " + Server() +
                                " --scene=" + SceneDir() + " --out=" + out.string() +
                                " --session=e2e-stream --max_detections=20 --video");
  ASSERT_EQ(run.exit_code, 0) << run.stdout_text;
  const std::vector<std::string> lines = Lines(run.stdout_text);
  ASSERT_EQ(lines.size(), 4u) << run.stdout_text;  // one per frame and the summary
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(lines[i].rfind("frame 00000" + std::to_string(i) + "  detections 20", 0), 0u)
        << lines[i];
    EXPECT_NE(lines[i].find("inference"), std::string::npos) << lines[i];
  }

  std::ifstream jsonl(out / "results.jsonl");
  std::vector<nlohmann::json> results;
  for (std::string line; std::getline(jsonl, line);) results.push_back(nlohmann::json::parse(line));
  ASSERT_EQ(results.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(results[i]["session_id"], "e2e-stream");
    EXPECT_EQ(results[i]["frame_index"], std::to_string(i));  // int64 fields are JSON strings
    EXPECT_EQ(results[i]["timestamp_us"], std::to_string(scene.frames[i].timestamp_us));
    EXPECT_EQ(results[i]["status"]["code"], 0);
    EXPECT_EQ(results[i]["detections"].size(), 20u);
    EXPECT_EQ(results[i]["used_history"], i > 0);
  }

  std::ifstream submission_file(out / "submission.json");
  const nlohmann::json submission = nlohmann::json::parse(submission_file);
  EXPECT_EQ(submission["meta"]["use_camera"], true);
  ASSERT_EQ(submission["results"].size(), 3u);
  for (int i = 0; i < 3; ++i) {
    const Frame& frame = scene.frames[i];
    const nlohmann::json& boxes = submission["results"][frame.sample_token];
    ASSERT_EQ(boxes.size(), 20u) << frame.sample_token;
    // Global = ego pose applied to the ego box (the synthetic ego rotates about z only).
    const nlohmann::json& ego = results[i]["detections"][0]["ego_box"]["center"];
    const Vec3 global = TransformPoint(
        frame.ego_pose, {ego.value("x", 0.0), ego.value("y", 0.0), ego.value("z", 0.0)});
    EXPECT_NEAR(boxes[0]["translation"][0].get<double>(), global[0], 1e-6);
    EXPECT_NEAR(boxes[0]["translation"][1].get<double>(), global[1], 1e-6);
    EXPECT_EQ(boxes[0]["detection_name"], results[i]["detections"][0]["class_name"]);
  }

  for (int i = 0; i < 3; ++i) {
    const std::string stem = "00000" + std::to_string(i);
    const cv::Mat bev = cv::imread((out / "bev" / (stem + ".png")).string());
    ASSERT_FALSE(bev.empty()) << stem;
    EXPECT_EQ(bev.size(), cv::Size(960, 960));
    const cv::Mat mosaic = cv::imread((out / "cameras" / (stem + ".jpg")).string());
    ASSERT_FALSE(mosaic.empty()) << stem;
    EXPECT_EQ(mosaic.size(), cv::Size(3 * 480, 2 * 270));  // 224 x 126 images, 480-pixel tiles
  }
  EXPECT_FALSE(fs::exists(out / "bev" / "000003.png"));
  ASSERT_TRUE(fs::exists(out / "bev.avi"));
  cv::VideoCapture video((out / "bev.avi").string());
  if (video.isOpened()) {
    int frames = 0;
    for (cv::Mat f; video.read(f);) ++frames;
    EXPECT_EQ(frames, 3);
  } else {
    EXPECT_GT(fs::file_size(out / "bev.avi"), 3u * 1000);
  }
}

TEST_F(SceneClientsTest, StreamWithForecastsAndPlanWritesTheMotionAndPlanningPredictions) {
  const Scene scene = ReadScene(SceneDir()).value();
  const fs::path out = *dir_ / "stream-e2e-out";
  const Output run = RunCommand(std::string(MAMBABEV_CLIENT_BINARY) + " stream " + Server() +
                                " --scene=" + SceneDir() + " --out=" + out.string() +
                                " --session=e2e-forecasts --max_detections=8 --forecasts --plan");
  ASSERT_EQ(run.exit_code, 0) << run.stdout_text;
  absl::StatusOr<Json> doc = ParseJsonFile((out / "e2e_predictions.json").string());
  ASSERT_TRUE(doc.ok()) << doc.status();
  absl::StatusOr<E2ePredictions> predictions =
      ParseE2ePredictions(*doc, "e2e_predictions.json", {true, true});
  ASSERT_TRUE(predictions.ok()) << predictions.status();
  ASSERT_EQ(predictions->results.size(), 3u);
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(predictions->results[i].first, scene.frames[i].sample_token);
    const E2eSamplePrediction& p = predictions->results[i].second;
    ASSERT_EQ(p.agents.size(), 8u);
    EXPECT_EQ(p.agents[0].modes.size(), 6u);
    EXPECT_TRUE(p.ego_plan.has_value());
  }
  std::ifstream jsonl(out / "results.jsonl");
  std::string line;
  ASSERT_TRUE(std::getline(jsonl, line));
  const nlohmann::json first = nlohmann::json::parse(line);
  EXPECT_EQ(first["plan"]["points"].size(), 6u);
  EXPECT_EQ(first["detections"][0]["forecasts"].size(), 6u);
  EXPECT_FALSE(cv::imread((out / "bev" / "000000.png").string()).empty());
}

TEST_F(SceneClientsTest, StreamRefusesForecastsFromAModelWithoutTheHeadBeforeSending) {
  testing::ServerProcess detection_only;
  const int port = detection_only.Start({"--metrics_listen=", "--preset=small", "--threads=1",
                                         "--preprocess_threads=1"});
  ASSERT_GT(port, 0) << detection_only.log();
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port);
  const absl::Time deadline = absl::Now() + absl::Seconds(60);
  while (absl::Now() < deadline && !client->CheckHealth().value_or(false)) {
    absl::SleepFor(absl::Milliseconds(100));
  }
  const fs::path out = *dir_ / "stream-no-head-out";
  const Output run = RunCommand(std::string(MAMBABEV_CLIENT_BINARY) +
                                " stream --server=127.0.0.1:" + std::to_string(port) +
                                " --scene=" + SceneDir() + " --out=" + out.string() +
                                " --session=no-head --forecasts 2>&1");
  EXPECT_EQ(run.exit_code, 2) << run.stdout_text;
  EXPECT_NE(run.stdout_text.find("--forecasts: the served model (small) has no motion head"),
            std::string::npos)
      << run.stdout_text;
  EXPECT_EQ(client->DescribeSession("no-head").status().code(), absl::StatusCode::kNotFound);
}

// The --json line(s) of a loadgen run.
std::vector<nlohmann::json> JsonLines(const Output& run) {
  std::vector<nlohmann::json> out;
  for (const std::string& line : Lines(run.stdout_text)) out.push_back(nlohmann::json::parse(line));
  return out;
}

int64_t ErrorCount(const nlohmann::json& report) {
  int64_t n = 0;
  for (const auto& [code, count] : report["errors"].items()) n += count.get<int64_t>();
  return n;
}

TEST_F(SceneClientsTest, LoadgenTwoSessionsOfThreeSyntheticFrames) {
  const Output run = RunCommand(std::string(MAMBABEV_LOADGEN_BINARY) + " " + Server() +
                                " --sessions=2 --frames=3 --json");
  ASSERT_EQ(run.exit_code, 0) << run.stdout_text;
  const std::vector<nlohmann::json> reports = JsonLines(run);
  ASSERT_EQ(reports.size(), 1u) << run.stdout_text;
  const nlohmann::json& r = reports[0];
  EXPECT_EQ(r["sessions"], 2);
  EXPECT_EQ(r["frames_sent"], 6);
  EXPECT_EQ(r["results"].get<int64_t>() + ErrorCount(r), 6);
  EXPECT_EQ(r["results"], 6);  // closed loop without a frame-rate limit: nothing refused
  EXPECT_TRUE(r["errors"].empty());
  EXPECT_GT(r["throughput_fps"].get<double>(), 0.0);
  const nlohmann::json& l = r["latency_ms"];
  EXPECT_GT(l["p50"].get<double>(), 0.0);
  EXPECT_LE(l["p50"].get<double>(), l["p90"].get<double>());
  EXPECT_LE(l["p90"].get<double>(), l["p99"].get<double>());
  EXPECT_LE(l["p99"].get<double>(), l["max"].get<double>());
  EXPECT_GE(r["mean_batch_size"].get<double>(), 1.0);
  EXPECT_LE(r["mean_batch_size"].get<double>(), 2.0);  // never two frames of one session
  int64_t batched = 0;
  for (const auto& [size, count] : r["batch_sizes"].items()) batched += count.get<int64_t>();
  EXPECT_EQ(batched, 6);
  EXPECT_GT(r["server_ms"]["inference"].get<double>(), 0.0);
  EXPECT_LE(r["server_ms"]["inference"].get<double>(), r["server_ms"]["total"].get<double>());
}

TEST_F(SceneClientsTest, LoadgenSweepsASceneCycledPastItsEnd) {
  const Output run = RunCommand(std::string(MAMBABEV_LOADGEN_BINARY) + " " + Server() +
                                " --sweep=1,2 --frames=4 --scene=" + SceneDir() + " --json");
  ASSERT_EQ(run.exit_code, 0) << run.stdout_text;
  const std::vector<nlohmann::json> reports = JsonLines(run);
  ASSERT_EQ(reports.size(), 2u) << run.stdout_text;
  for (int k = 0; k < 2; ++k) {
    EXPECT_EQ(reports[k]["sessions"], k + 1);
    EXPECT_EQ(reports[k]["frames_sent"], 4 * (k + 1));
    // Frame 3 repeats frame 0 a cycle later: a later timestamp, so it is not OUT_OF_RANGE.
    EXPECT_EQ(reports[k]["results"], 4 * (k + 1)) << reports[k].dump();
  }
}

}  // namespace
}  // namespace mambabev
