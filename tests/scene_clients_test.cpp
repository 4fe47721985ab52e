// mambabev-client stream and mambabev-loadgen as subprocesses against build/bin/mambabev-server
// (small-e2e preset, random weights) on a synthetic scene made by the scene tools: outputs,
// per-frame server and client latencies, --realtime pacing, and the two stream-level
// RESOURCE_EXHAUSTED cases (a frame over the message size limit; the stream limit).
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <functional>
#include <memory>
#include <optional>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include <sys/wait.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>

#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "client/scene_stream.h"
#include "scene/json_cursor.h"
#include "scene/scene_io.h"
#include "tests/server_process.h"
#include "tests/test_server.h"
#include "tools/eval/e2e_predictions.h"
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

// Runs `command` through the shell, calling `on_line` with each line of its stdout as it comes;
// returns the exit code (-1 when it did not exit normally).
int RunCommandByLine(const std::string& command,
                     const std::function<void(const std::string&)>& on_line) {
  FILE* pipe = popen(command.c_str(), "r");
  if (pipe == nullptr) return -1;
  char buffer[8192];
  while (fgets(buffer, sizeof(buffer), pipe) != nullptr) on_line(buffer);
  const int status = pclose(pipe);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

std::vector<std::string> Lines(const std::string& text) {
  return absl::StrSplit(text, '\n', absl::SkipEmpty());
}

// The server / client / wait milliseconds of an OK result's line of `mambabev-client stream`.
struct LineTimes {
  double server_ms = -1, client_ms = -1, wait_ms = -1;
};
std::optional<LineTimes> TimesOfLine(const std::string& line) {
  static const std::regex pattern(
      "  server ([0-9.]+) ms  client ([0-9.]+) ms  wait ([0-9.]+) ms  batch ");
  std::smatch m;
  if (!std::regex_search(line, m, pattern)) return std::nullopt;
  return LineTimes{std::stod(m[1]), std::stod(m[2]), std::stod(m[3])};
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
    // A 2 MiB message limit: every frame of these tests fits (raw loadgen frames are ~0.5 MiB)
    // but the oversized scene's does not.
    port_ = server_->Start({"--metrics_listen=", "--preset=small-e2e", "--threads=1",
                            "--preprocess_threads=1", "--max_session_fps=0",
                            "--max_message_bytes=" + std::to_string(kMaxMessageBytes)});
    if (port_ > 0) {
      serving_ = testing::AwaitServing(*testing::ConnectTo(port_));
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

  static constexpr int kMaxMessageBytes = 2 << 20;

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
                                " --session=e2e-stream --max_detections=20 --video --mcap=" +
                                (out / "scene.mcap").string());
  ASSERT_EQ(run.exit_code, 0) << run.stdout_text;
  const std::vector<std::string> lines = Lines(run.stdout_text);
  ASSERT_EQ(lines.size(), 4u) << run.stdout_text;  // one per frame and the summary
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(lines[i].rfind("frame 00000" + std::to_string(i) + "  detections 20", 0), 0u)
        << lines[i];
    EXPECT_NE(lines[i].find("inference"), std::string::npos) << lines[i];
    // The server's latency and the client's round trip, apart: server <= client.
    const std::optional<LineTimes> times = TimesOfLine(lines[i]);
    ASSERT_TRUE(times.has_value()) << lines[i];
    EXPECT_GT(times->server_ms, 0.0) << lines[i];
    EXPECT_LE(times->server_ms, times->client_ms + 0.1) << lines[i];  // 0.1: the printed rounding
    EXPECT_NEAR(times->wait_ms, times->client_ms - times->server_ms, 0.15) << lines[i];
  }
  EXPECT_NE(lines[3].find("3 results (3 OK, 0 failed, 0 without history), 1 stream call, stream OK; server mean "),
            std::string::npos)
      << lines[3];
  EXPECT_NE(lines[3].find(", client mean "), std::string::npos) << lines[3];
  EXPECT_NE(lines[3].find(", wait mean "), std::string::npos) << lines[3];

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
  // The video: one BEV picture per frame, at the pictures' size.
  ASSERT_TRUE(fs::exists(out / "bev.avi"));
  cv::VideoCapture video((out / "bev.avi").string());
  ASSERT_TRUE(video.isOpened()) << "OpenCV cannot read " << (out / "bev.avi");
  EXPECT_EQ(video.get(cv::CAP_PROP_FRAME_COUNT), 3.0);
  int frames = 0;
  for (cv::Mat f; video.read(f); ++frames) EXPECT_EQ(f.size(), cv::Size(960, 960)) << frames;
  EXPECT_EQ(frames, 3);

  // The recording, read back by the independent MCAP reader: per frame the ego and six camera
  // transforms, each camera's image and calibration; per result its detections (the results'
  // counts) and the ego.
  const Output read = RunCommand(std::string("node ") + MAMBABEV_SOURCE_DIR +
                                 "/tests/mcap/read_mcap.mjs " + (out / "scene.mcap").string());
  ASSERT_EQ(read.exit_code, 0) << read.stdout_text;
  const nlohmann::json recording = nlohmann::json::parse(read.stdout_text);
  std::map<int, std::string> topics;
  for (const auto& c : recording["channels"]) topics[c["id"]] = c["topic"];
  std::map<std::string, std::vector<nlohmann::json>> by_topic;
  for (const auto& m : recording["messages"]) {
    by_topic[topics[m["channelId"]]].push_back(nlohmann::json::parse(m["data"].get<std::string>()));
  }
  EXPECT_EQ(by_topic["/tf"].size(), 3u * 7u);
  EXPECT_EQ(by_topic["/CAM_FRONT/image"].size(), 3u);
  EXPECT_EQ(by_topic["/CAM_BACK_RIGHT/calibration"].size(), 3u);
  ASSERT_EQ(by_topic["/detections"].size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(by_topic["/detections"][i]["entities"].size(), results[i]["detections"].size() + 1)
        << i;  // one per detection, and the ego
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
  ASSERT_TRUE(testing::AwaitServing(*client)) << "never SERVING";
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

// --realtime sends frame k at t0 + (ts_k - ts_0): three frames at 2 Hz take at least 1 s, and the
// client's round trip is then the server's latency plus little waiting.
TEST_F(SceneClientsTest, StreamRealtimeSendsAtTheScenesTimestamps) {
  const Scene scene = ReadScene(SceneDir()).value();
  ASSERT_EQ(scene.frames.size(), 3u);
  const double span_s = (scene.frames[2].timestamp_us - scene.frames[0].timestamp_us) * 1e-6;
  ASSERT_NEAR(span_s, 1.0, 1e-6);  // synth's default 2 Hz
  const fs::path out = *dir_ / "stream-realtime-out";
  const absl::Time start = absl::Now();
  std::vector<absl::Duration> line_at;
  std::vector<std::string> lines;
  const int exit_code = RunCommandByLine(
      std::string(MAMBABEV_CLIENT_BINARY) + " stream " + Server() + " --scene=" + SceneDir() +
          " --out=" + out.string() + " --session=e2e-realtime --max_detections=5 --realtime",
      [&](const std::string& line) {
        line_at.push_back(absl::Now() - start);
        lines.push_back(line);
      });
  const double wall_s = absl::ToDoubleSeconds(absl::Now() - start);
  ASSERT_EQ(exit_code, 0) << absl::StrJoin(lines, "");
  ASSERT_EQ(lines.size(), 4u) << absl::StrJoin(lines, "");
  EXPECT_GE(wall_s, span_s);
  // Frame 2 left the client no earlier than 1 s after frame 0; its result line can come no
  // earlier than that after the command started.
  EXPECT_GE(absl::ToDoubleSeconds(line_at[2]), span_s) << lines[2];
  for (int i = 0; i < 3; ++i) {
    const std::optional<LineTimes> times = TimesOfLine(lines[i]);
    ASSERT_TRUE(times.has_value()) << lines[i];
    EXPECT_LE(times->server_ms, times->client_ms + 0.1) << lines[i];
  }
}

// A frame over the server's --max_message_bytes ends the stream RESOURCE_EXHAUSTED from gRPC
// itself, without the retry hint: the command stops at once with an error naming the limit, and
// neither reopens the stream nor resends the frame.
TEST_F(SceneClientsTest, StreamStopsOnAFrameOverTheMessageSizeLimitWithoutResending) {
  const fs::path scene_dir = *dir_ / "oversized-scene";
  fs::remove_all(scene_dir);
  fs::copy(SceneDir(), scene_dir, fs::copy_options::recursive);
  const Scene scene = ReadScene(scene_dir.string()).value();
  // Frame 0's first image: a JPEG header and 3 MiB of padding (gRPC refuses it before any decode).
  const size_t big = 3u << 20;
  {
    std::ofstream image(scene_dir / scene.frames[0].cameras[0].image_path,
                        std::ios::binary | std::ios::trunc);
    image << std::string("\xFF\xD8\xFF\xE0", 4) << std::string(big, '\0');
  }
  const fs::path out = *dir_ / "stream-oversized-out";
  const absl::Time start = absl::Now();
  const Output run = RunCommand(std::string(MAMBABEV_CLIENT_BINARY) + " stream " + Server() +
                                " --scene=" + scene_dir.string() + " --out=" + out.string() +
                                " --session=e2e-oversized --attempts=4 2>&1");
  const absl::Duration took = absl::Now() - start;
  EXPECT_EQ(run.exit_code, 1) << run.stdout_text;
  EXPECT_LT(took, absl::Seconds(20)) << run.stdout_text;
  EXPECT_NE(run.stdout_text.find("3 results (0 OK, 3 failed, 0 without history), 1 stream call, stream RESOURCE_EXHAUSTED"),
            std::string::npos)
      << run.stdout_text;
  EXPECT_NE(run.stdout_text.find("the server's --max_message_bytes"), std::string::npos)
      << run.stdout_text;
  EXPECT_NE(run.stdout_text.find("not retried"), std::string::npos) << run.stdout_text;
  std::smatch largest;
  ASSERT_TRUE(std::regex_search(run.stdout_text, largest,
                                std::regex("the largest, frame 0, is ([0-9]+) bytes; not resent")))
      << run.stdout_text;
  EXPECT_GT(std::stoull(largest[1]), big);
  EXPECT_EQ(run.stdout_text.find("reopening"), std::string::npos) << run.stdout_text;
  // Nothing reached the service: the session was never started.
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port_);
  EXPECT_EQ(client->DescribeSession("e2e-oversized").status().code(),
            absl::StatusCode::kNotFound);
  // The library's unary call classifies the same way: one attempt, the same clear error.
  const v1::ModelInfo info = client->GetModelInfo().value();
  v1::Frame frame = testing::SceneFrame(info, "e2e-oversized-detect", 0, true);
  frame.mutable_cameras(0)->set_data(std::string(big, '\0'));
  std::unique_ptr<client::MambaBevClient> retrying = testing::ConnectTo(port_, /*max_attempts=*/4);
  const absl::StatusOr<v1::FrameResult> result = retrying->Detect(frame);
  EXPECT_EQ(result.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(result.status().message().find("not retried"), std::string::npos) << result.status();
}

// The server's stream limit refuses the stream with the retry hint: the command reopens it after
// the hint and streams the whole scene.
TEST_F(SceneClientsTest, StreamRefusedByTheStreamLimitIsReopenedAfterTheHint) {
  testing::ServerProcess limited;
  const int port = limited.Start({"--metrics_listen=", "--preset=small", "--threads=1",
                                  "--preprocess_threads=1", "--max_session_fps=0",
                                  "--max_concurrent_streams=1"});
  ASSERT_GT(port, 0) << limited.log();
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port);
  ASSERT_TRUE(testing::AwaitServing(*client)) << "never SERVING";
  const v1::ModelInfo info = client->GetModelInfo().value();
  // Holds the server's only stream until the command has been refused once.
  auto held = std::make_unique<client::SceneStream>(client.get(), "holder");
  ASSERT_TRUE(held->Send(testing::SceneFrame(info, "holder", 0, true)));
  v1::FrameResult first;
  ASSERT_TRUE(held->Read(&first));  // the stream is registered on the server
  ASSERT_EQ(first.status().code(), 0) << first.status().message();
  auto release = [&held] {
    if (held == nullptr) return;
    held->CloseSend();
    for (v1::FrameResult r; held->Read(&r);) {
    }
    EXPECT_TRUE(held->Finish().ok());
    held.reset();
  };

  const fs::path out = *dir_ / "stream-limited-out";
  std::vector<std::string> lines;
  int reopenings = 0;
  const int exit_code = RunCommandByLine(
      std::string(MAMBABEV_CLIENT_BINARY) + " stream --server=127.0.0.1:" +
          std::to_string(port) + " --scene=" + SceneDir() + " --out=" + out.string() +
          " --session=e2e-limited --max_detections=5 --attempts=10 2>&1",
      [&](const std::string& line) {
        lines.push_back(line);
        if (line.find("reopening it in") != std::string::npos) {
          ++reopenings;
          release();
        }
      });
  release();
  const std::string text = absl::StrJoin(lines, "");
  EXPECT_EQ(exit_code, 0) << text;
  EXPECT_GE(reopenings, 1) << text;
  EXPECT_NE(text.find("stream refused (RESOURCE_EXHAUSTED"), std::string::npos) << text;
  EXPECT_NE(text.find("3 results (3 OK, 0 failed, 0 without history), " + std::to_string(reopenings + 1) +
                      " stream calls, stream OK"),
            std::string::npos)
      << text;
  EXPECT_EQ(client->DescribeSession("e2e-limited").value().frames_processed(), 3);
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
