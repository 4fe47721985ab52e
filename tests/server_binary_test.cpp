// build/bin/mambabev-server as a subprocess: it reports its port, turns SERVING once the model is
// loaded, answers a Detect, and on SIGTERM drains and exits 0 — also in the middle of streams.
#include <gtest/gtest.h>

#include <csignal>
#include <cstdio>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <sys/wait.h>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "client/scene_stream.h"
#include "tests/server_process.h"
#include "tests/test_server.h"

namespace mambabev {
namespace {

using testing::AwaitServing;

TEST(ServerBinaryTest, ServesADetectAndExitsCleanlyOnSigterm) {
  testing::ServerProcess process;
  const int port = process.Start({"--metrics_listen=127.0.0.1:0", "--preset=small",
                                  "--threads=1", "--preprocess_threads=1",
                                  "--shutdown_grace_ms=5000", "--state_location=host"});
  ASSERT_GT(port, 0) << process.log();
  EXPECT_GT(process.metrics_port(), 0) << process.log();
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port);
  ASSERT_TRUE(AwaitServing(*client)) << "never SERVING";
  const v1::ModelInfo info = client->GetModelInfo().value();
  EXPECT_EQ(info.preset(), "small");
  EXPECT_EQ(info.state_location(), "host");
  EXPECT_EQ(info.session_capacity(), 64);
  absl::StatusOr<v1::FrameResult> result =
      client->Detect(testing::SceneFrame(info, "binary", 0, true));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->frame_index(), 0);
  EXPECT_EQ(process.Stop(SIGTERM, absl::Seconds(15)), 0);
}

// What one client stream saw.
struct StreamOutcome {
  int sent = 0;
  std::vector<v1::FrameResult> results;
  absl::Status finish;
};

// The messages of a frame answered UNAVAILABLE because of the shutdown: read after the drain began
// (the service's or the batcher's refusal), or admitted but not started by the drain's deadline.
constexpr char kShuttingDown[] = "the server is shutting down";
constexpr char kNotStartedByTheDeadline[] = "the server shut down before this frame ran";

// SIGTERM in the middle of three busy streams. The drain either finishes every admitted frame
// within --shutdown_grace_ms or, on a slow or loaded machine, passes its deadline and answers the
// frames not started by then UNAVAILABLE (server/core/batcher.h Drain); server/main.cpp exits 0
// in both cases and its drain_end log line says which, with its counts. What must hold either
// way: each stream's results answer an in-order prefix of its frames, each frame at most once,
// every OK result before every UNAVAILABLE one (both for the shutdown only), and the stream ends
// UNAVAILABLE (or OK once every frame was answered after the client's half-close: the server
// refuses frames read during the drain at once, so a fast writer may get all its frames
// answered); and the drain's counts agree with what the clients were answered.
void SigtermUnderLoad(int64_t shutdown_grace_ms) {
  testing::ServerProcess process;
  const int port = process.Start({"--metrics_listen=", "--preset=small", "--threads=1",
                                  "--preprocess_threads=1", "--max_batch_size=3",
                                  "--max_session_fps=0",
                                  "--shutdown_grace_ms=" + std::to_string(shutdown_grace_ms)});
  ASSERT_GT(port, 0) << process.log();
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(port);
  ASSERT_TRUE(AwaitServing(*client)) << "never SERVING";
  const v1::ModelInfo info = client->GetModelInfo().value();

  constexpr int kStreams = 3;
  constexpr int kFramesPerStream = 400;  // far more than run before the signal
  std::vector<StreamOutcome> outcomes(kStreams);
  absl::Mutex mu;
  std::vector<int> answered(kStreams, 0);
  std::vector<std::thread> readers;
  for (int s = 0; s < kStreams; ++s) {
    readers.emplace_back([&, s] {
      const std::string session = "load-" + std::to_string(s);
      client::SceneStream stream(client.get(), session);
      StreamOutcome& out = outcomes[s];
      std::thread writer([&] {
        for (int i = 0; i < kFramesPerStream; ++i) {
          if (!stream.Send(testing::SceneFrame(info, session, i, i == 0))) break;
          ++out.sent;
        }
        stream.CloseSend();
      });
      v1::FrameResult r;
      while (stream.Read(&r)) {
        out.results.push_back(r);
        absl::MutexLock lock(&mu);
        ++answered[s];
      }
      writer.join();
      out.finish = stream.Finish();
    });
  }
  {
    // Every stream under way (a result each), however slow the machine.
    absl::MutexLock lock(&mu);
    auto all_started = [&answered]() {
      for (int n : answered) {
        if (n < 1) return false;
      }
      return true;
    };
    mu.Await(absl::Condition(&all_started));
  }
  // The drain takes at most the grace + 2 s of flushing + one batch; a generous bound.
  const int exit_status = process.Stop(SIGTERM, absl::Seconds(60));
  for (std::thread& t : readers) t.join();
  EXPECT_EQ(exit_status, 0);  // both when the drain finished and when it passed its deadline
  const std::string log = process.RestOfLog();
  EXPECT_EQ(testing::LogLinesOf(log, "signal_received").size(), 1u) << log;
  const std::vector<std::string> drain_start = testing::LogLinesOf(log, "drain_start");
  const std::vector<std::string> drain_end = testing::LogLinesOf(log, "drain_end");
  ASSERT_EQ(drain_start.size(), 1u) << log;
  ASSERT_EQ(drain_end.size(), 1u) << log;
  EXPECT_EQ(testing::LogField(drain_start[0], "open_streams"), std::to_string(kStreams));
  const int64_t grace_left_ms = std::stoll(testing::LogField(drain_start[0], "grace_ms"));
  EXPECT_GE(grace_left_ms, 0);
  EXPECT_LE(grace_left_ms, shutdown_grace_ms);
  const std::string in_time = testing::LogField(drain_end[0], "in_time");
  ASSERT_TRUE(in_time == "true" || in_time == "false") << drain_end[0];
  const bool drained = in_time == "true";
  const bool deadline_passed = !drained;
  auto count = [&](const char* key) { return std::stoi(testing::LogField(drain_end[0], key)); };
  EXPECT_EQ(count("frames_finished") + count("frames_unstarted"), count("frames_pending"));
  if (drained) {
    EXPECT_EQ(count("frames_unstarted"), 0) << drain_end[0];
  }

  int ok = 0, unavailable = 0, refused_results = 0, not_started_results = 0;
  for (int s = 0; s < kStreams; ++s) {
    const StreamOutcome& out = outcomes[s];
    // The results answer a prefix of the frames sent, in order, each frame once: a client resends
    // exactly the frames after the last result to another replica. A lost, duplicated or
    // reordered result shifts the timestamps below.
    ASSERT_GE(out.results.size(), 1u) << "stream " << s;
    ASSERT_LE(static_cast<int>(out.results.size()), out.sent) << "stream " << s;
    bool unavailable_seen = false;
    int stream_ok = 0;
    for (size_t i = 0; i < out.results.size(); ++i) {
      const v1::FrameResult& r = out.results[i];
      EXPECT_EQ(r.session_id(), "load-" + std::to_string(s));
      EXPECT_EQ(r.timestamp_us(), 1'000'000 + 500'000 * static_cast<int64_t>(i))
          << "stream " << s << " result " << i;
      if (r.status().code() == 0) {
        ++ok;
        ++stream_ok;
        EXPECT_FALSE(unavailable_seen) << "a frame ran after one was refused for the shutdown";
        EXPECT_EQ(r.frame_index(), static_cast<int64_t>(i));
        continue;
      }
      ++unavailable;
      unavailable_seen = true;
      ASSERT_EQ(r.status().code(), static_cast<int>(absl::StatusCode::kUnavailable))
          << r.status().message();
      const std::string& message = r.status().message();
      const bool refused = message.rfind(kShuttingDown, 0) == 0;
      const bool not_started = message == kNotStartedByTheDeadline;
      EXPECT_TRUE(refused || not_started) << message;
      refused_results += refused ? 1 : 0;
      not_started_results += not_started ? 1 : 0;
      // Only a drain that passed its deadline leaves admitted frames unstarted.
      if (not_started) {
        EXPECT_TRUE(deadline_passed) << log;
      }
    }
    EXPECT_LT(stream_ok, kFramesPerStream) << "the signal came too late";
    // The stream ends UNAVAILABLE; or, when the server kept answering (refusing) frames until the
    // client had sent its last one and half-closed, every frame has its result and the stream
    // ends OK, as after any half-close.
    if (out.finish.ok()) {
      EXPECT_EQ(static_cast<int>(out.results.size()), kFramesPerStream) << "stream " << s;
    } else {
      EXPECT_EQ(out.finish.code(), absl::StatusCode::kUnavailable) << out.finish;
      EXPECT_EQ(out.finish.message(), kShuttingDown);
    }
  }
  // The drain's counts cover every such answer that reached a client.
  EXPECT_LE(refused_results, count("frames_refused")) << drain_end[0];
  EXPECT_LE(not_started_results, count("frames_unstarted")) << drain_end[0];
  // Which way it went, for the log of a run on a slow machine.
  std::printf("grace %lld ms: drain %s; %d OK and %d UNAVAILABLE results over %d streams\n",
              static_cast<long long>(shutdown_grace_ms),
              drained ? "finished in time" : "passed its deadline", ok, unavailable, kStreams);
}

// A 3 s grace: on a quiet machine the drain finishes in time; on a loaded one it may not.
// SIGTERM while the model loads ends the server at once with exit 0 instead of after the load:
// the base preset's random initialisation and warm-up on this CPU take far longer than the 10 s
// allowed here.
TEST(ServerBinaryTest, SigtermDuringTheModelLoadStopsWithoutWaitingForIt) {
  testing::ServerProcess process;
  const int port = process.Start({"--metrics_listen=", "--preset=base", "--threads=1"});
  ASSERT_GT(port, 0) << process.log();
  EXPECT_EQ(process.Stop(SIGTERM, absl::Seconds(10)), 0);
  const std::vector<std::string> stopped =
      testing::LogLinesOf(process.RestOfLog(), "stopped_during_model_load");
  ASSERT_EQ(stopped.size(), 1u);
  EXPECT_EQ(testing::LogField(stopped[0], "signal"), "SIGTERM");
}

// Runs the server binary with `flags` to its exit; its stdout, and its exit status in *exit_code.
std::string RunToExit(const std::string& flags, int* exit_code) {
  FILE* pipe = popen(absl::StrCat(MAMBABEV_SERVER_BINARY, " ", flags, " 2>/dev/null").c_str(), "r");
  std::string out;
  char buffer[512];
  size_t n = 0;
  while ((n = fread(buffer, 1, sizeof(buffer), pipe)) > 0) out.append(buffer, n);
  const int status = pclose(pipe);
  *exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

TEST(ServerBinaryTest, PrintCapacityReportsTheLimitThatBindsWithoutReadingWeights) {
  int code = -1;
  // base: 200 x 200 x 256 float32 = 40,960,000 bytes a session; the default 1 GiB holds 26.
  EXPECT_EQ(RunToExit("--preset=base --weights=/absent.safetensors --print_capacity", &code),
            "{\"bound_by\":\"max_state_bytes\",\"max_sessions\":64,\"max_state_bytes\":1073741824,"
            "\"model\":\"base\",\"session_capacity\":26,\"state_bytes_per_session\":40960000}\n");
  EXPECT_EQ(code, 0);
  // float16 state halves the map: 52 fit, so --max_sessions binds.
  EXPECT_EQ(RunToExit("--preset=base --fp16_state --max_sessions=40 --print_capacity", &code),
            "{\"bound_by\":\"max_sessions\",\"max_sessions\":40,\"max_state_bytes\":1073741824,"
            "\"model\":\"base\",\"session_capacity\":40,\"state_bytes_per_session\":20480000}\n");
  EXPECT_EQ(code, 0);
  EXPECT_EQ(RunToExit("--preset=base --max_state_bytes=10 --print_capacity", &code), "");
  EXPECT_EQ(code, 2);
}

// The command-line rules of every binary (base/command_line.h): a flag given twice, one the
// server does not take, a positional argument and a value a flag cannot take each end it with
// exit code 2 and a config_refused log line naming the argument, before anything listens.
TEST(ServerBinaryTest, RefusesARepeatedUnknownOrPositionalArgumentWithExitTwo) {
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{"--threads=1", "--threads=2"},
       " error config_refused flag=threads reason=\"--threads given twice\""},
      {{"--thread=1"}, " error config_refused flag=thread reason=\"unknown flag --thread\""},
      {{"small"},
       R"( error config_refused flag=small reason="expected --flag=value, got \"small\"")"},
      {{"--state_location=gpu"},
       R"( error config_refused flag=state_location reason="--state_location: expected device )"
       R"(or host, got \"gpu\"")"},
  };
  for (const auto& [flags, message] : cases) {
    testing::ServerProcess process;
    EXPECT_EQ(process.Start(flags), 0) << process.log();
    EXPECT_EQ(process.Stop(0, absl::Seconds(10)), 2) << message;
    EXPECT_NE((process.log() + process.RestOfLog()).find(message), std::string::npos)
        << process.log();
  }
}

TEST(ServerBinaryTest, SigtermUnderLoadAnswersEveryAcceptedFrameInOrderAndExitsZero) {
  SigtermUnderLoad(3000);
}

// No grace at all: the drain's deadline has passed when it starts, so (unless nothing was queued
// at that instant) the frames not yet running are answered UNAVAILABLE; the same contract holds.
TEST(ServerBinaryTest, SigtermWithoutGraceAnswersTheUnstartedFramesUnavailableInOrder) {
  SigtermUnderLoad(0);
}

}  // namespace
}  // namespace mambabev
