#include "client/scene_sender.h"

#include <gtest/gtest.h>

#include <map>
#include <memory>
#include <string>
#include <vector>

#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server.h>
#include <grpcpp/server_builder.h>

#include "absl/synchronization/mutex.h"

namespace mambabev::client {
namespace {

// A replica's session rules in miniature: a frame of an unknown session without start_of_scene
// is refused FAILED_PRECONDITION; a timestamp not after the session's last is OUT_OF_RANGE;
// otherwise the frame runs (OK, used_history unless it started the session). Faults, each once:
// break the stream (UNAVAILABLE) before or after running the frame with timestamp `break_at_us`,
// or forget the session just before the frame with timestamp `forget_at_us`. `always_unavailable`
// ends every stream UNAVAILABLE at once.
class FaultyReplica final : public v1::MambaBEV::Service {
 public:
  int64_t break_at_us = -1;
  bool break_after_running = false;
  int64_t forget_at_us = -1;
  // Drain: on one stream, answer this frame and every later one UNAVAILABLE without running them.
  int64_t refuse_unavailable_from_us = -1;
  bool always_unavailable = false;

  int streams() {
    absl::MutexLock lock(&mu_);
    return streams_;
  }
  // Frames received with start_of_scene, by timestamp.
  std::vector<int64_t> starts() {
    absl::MutexLock lock(&mu_);
    return starts_;
  }

  grpc::Status StreamScene(grpc::ServerContext*,
                           grpc::ServerReaderWriter<v1::FrameResult, v1::Frame>* stream) override {
    {
      absl::MutexLock lock(&mu_);
      ++streams_;
      if (always_unavailable) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "down");
    }
    bool draining = false;
    for (v1::Frame frame; stream->Read(&frame);) {
      v1::FrameResult result;
      bool break_now = false;
      {
        absl::MutexLock lock(&mu_);
        const int64_t ts = frame.timestamp_us();
        if (ts == forget_at_us) {
          last_.erase(frame.session_id());
          forget_at_us = -1;
        }
        if (ts == break_at_us && !break_after_running) {
          break_at_us = -1;
          return grpc::Status(grpc::StatusCode::UNAVAILABLE, "broken before running");
        }
        if (ts == break_at_us) {
          break_at_us = -1;
          break_now = true;
        }
        if (ts == refuse_unavailable_from_us) {
          refuse_unavailable_from_us = -1;
          draining = true;
        }
        if (draining) {
          result.set_timestamp_us(ts);
          result.mutable_status()->set_code(grpc::StatusCode::UNAVAILABLE);
          result.mutable_status()->set_message("the server shut down before this frame ran");
        } else {
          result = Run(frame);
        }
      }
      if (break_now) return grpc::Status(grpc::StatusCode::UNKNOWN, "Stream removed");
      if (!stream->Write(result)) break;
    }
    return grpc::Status::OK;
  }

 private:
  v1::FrameResult Run(const v1::Frame& frame) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    v1::FrameResult result;
    result.set_timestamp_us(frame.timestamp_us());
    auto last = last_.find(frame.session_id());
    if (frame.start_of_scene()) {
      starts_.push_back(frame.timestamp_us());
      last_[frame.session_id()] = frame.timestamp_us();
      return result;
    }
    if (last == last_.end()) {
      result.mutable_status()->set_code(grpc::StatusCode::FAILED_PRECONDITION);
      result.mutable_status()->set_message("restart the scene");
    } else if (frame.timestamp_us() <= last->second) {
      result.mutable_status()->set_code(grpc::StatusCode::OUT_OF_RANGE);
      result.mutable_status()->set_message("timestamp not after the session's previous");
    } else {
      last->second = frame.timestamp_us();
      result.set_used_history(true);
    }
    return result;
  }

  absl::Mutex mu_;
  std::map<std::string, int64_t> last_ ABSL_GUARDED_BY(mu_);
  std::vector<int64_t> starts_ ABSL_GUARDED_BY(mu_);
  int streams_ ABSL_GUARDED_BY(mu_) = 0;
};

constexpr int kFrames = 8;

class SceneSenderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(&replica_);
    server_ = builder.BuildAndStart();
    ASSERT_NE(port, 0);
    options_.target = "127.0.0.1:" + std::to_string(port);
    options_.stream_timeout_ms = 20'000;
    options_.stream_retry.initial_backoff_ms = 1;
    options_.stream_retry.max_backoff_ms = 4;
  }
  void TearDown() override { server_->Shutdown(); }

  // Sends kFrames frames (timestamps 1000 * (i + 1)); the codes of the results, by index.
  std::map<int64_t, std::vector<int>> SendScene(absl::Status* status, SceneCounts* counts) {
    std::unique_ptr<MambaBevClient> client = MambaBevClient::Create(options_).value();
    SceneSender sender(client.get(), "scene");
    std::map<int64_t, std::vector<int>> codes;
    *status = sender.Run(
        [](int64_t i) -> std::optional<v1::Frame> {
          if (i >= kFrames) return std::nullopt;
          v1::Frame frame;
          frame.set_timestamp_us(1'000 * (i + 1));
          frame.set_start_of_scene(i == 0);
          return frame;
        },
        [&](int64_t i, const v1::FrameResult& r) {
          EXPECT_EQ(r.timestamp_us(), 1'000 * (i + 1));
          EXPECT_EQ(static_cast<int64_t>(codes.size()), i) << "results out of order";
          codes[i].push_back(r.status().code());
        });
    *counts = sender.counts();
    return codes;
  }

  FaultyReplica replica_;
  std::unique_ptr<grpc::Server> server_;
  ClientOptions options_;
};

std::map<int64_t, std::vector<int>> AllOk() {
  std::map<int64_t, std::vector<int>> codes;
  for (int i = 0; i < kFrames; ++i) codes[i] = {0};
  return codes;
}

TEST_F(SceneSenderTest, AStreamBrokenBeforeAFrameRanIsReopenedAndTheFrameResent) {
  replica_.break_at_us = 4'000;
  absl::Status status;
  SceneCounts counts;
  EXPECT_EQ(SendScene(&status, &counts), AllOk());
  EXPECT_TRUE(status.ok()) << status;
  EXPECT_EQ(replica_.streams(), 2);
  EXPECT_EQ(counts.frames, kFrames);
  EXPECT_EQ(counts.ok, kFrames);
  EXPECT_EQ(counts.failed, 0);
  EXPECT_EQ(counts.stream_restarts, 1);
  EXPECT_EQ(counts.without_history, 0);  // the replica kept the session
  EXPECT_GE(counts.resent, 1);
}

// The result of frame 3 is lost with the stream, but the replica ran it: resent, it is refused
// OUT_OF_RANGE, which is its one final result; the frames after it run.
TEST_F(SceneSenderTest, AResentFrameTheReplicaHadRunGetsOneOutOfRangeResult) {
  replica_.break_at_us = 4'000;
  replica_.break_after_running = true;
  absl::Status status;
  SceneCounts counts;
  std::map<int64_t, std::vector<int>> expected = AllOk();
  expected[3] = {grpc::StatusCode::OUT_OF_RANGE};
  EXPECT_EQ(SendScene(&status, &counts), expected);
  EXPECT_TRUE(status.ok()) << status;
  EXPECT_EQ(counts.ok, kFrames - 1);
  EXPECT_EQ(counts.failed, 1);
  EXPECT_EQ(counts.stream_restarts, 1);
}

// The replica forgets the session at frame 3 (as one the session moved to does not know it):
// frame 3 is refused FAILED_PRECONDITION, resent with start_of_scene, and runs without history.
TEST_F(SceneSenderTest, AFrameOfAnUnknownSessionIsResentWithStartOfScene) {
  replica_.forget_at_us = 4'000;
  absl::Status status;
  SceneCounts counts;
  EXPECT_EQ(SendScene(&status, &counts), AllOk());
  EXPECT_TRUE(status.ok()) << status;
  EXPECT_EQ(replica_.starts(), (std::vector<int64_t>{1'000, 4'000}));
  EXPECT_EQ(counts.without_history, 1);
  EXPECT_EQ(counts.stream_restarts, 1);
}

// A draining replica answers frames UNAVAILABLE without running them: they are resent on a new
// stream and run there with the session's history.
TEST_F(SceneSenderTest, FramesAnsweredUnavailableAreResentOnANewStream) {
  replica_.refuse_unavailable_from_us = 4'000;
  absl::Status status;
  SceneCounts counts;
  EXPECT_EQ(SendScene(&status, &counts), AllOk());
  EXPECT_TRUE(status.ok()) << status;
  EXPECT_EQ(replica_.streams(), 2);
  EXPECT_EQ(counts.stream_restarts, 1);
  EXPECT_EQ(counts.without_history, 0);
  EXPECT_EQ(counts.failed, 0);
}

// Every stream fails: after stream_retry.max_attempts calls the scene ends, and each frame the
// source gave has one UNAVAILABLE result.
TEST_F(SceneSenderTest, AfterTheLastAttemptEveryFrameGetsTheStreamsError) {
  replica_.always_unavailable = true;
  options_.stream_retry.max_attempts = 3;
  absl::Status status;
  SceneCounts counts;
  const std::map<int64_t, std::vector<int>> codes = SendScene(&status, &counts);
  EXPECT_EQ(status.code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(replica_.streams(), 3);
  EXPECT_EQ(counts.stream_restarts, 2);
  ASSERT_FALSE(codes.empty());
  EXPECT_EQ(counts.frames, static_cast<int64_t>(codes.size()));
  EXPECT_EQ(counts.failed, counts.frames);
  for (const auto& [index, frame_codes] : codes) {
    EXPECT_EQ(frame_codes, std::vector<int>{grpc::StatusCode::UNAVAILABLE}) << index;
  }
}

// Nothing listens: each attempt's connect gives up after connect_timeout_ms, UNAVAILABLE.
TEST_F(SceneSenderTest, AnAddressThatRefusesConnectionsEndsTheSceneUnavailable) {
  server_->Shutdown();
  options_.connect_timeout_ms = 100;
  options_.stream_retry.max_attempts = 2;
  absl::Status status;
  SceneCounts counts;
  const std::map<int64_t, std::vector<int>> codes = SendScene(&status, &counts);
  EXPECT_EQ(status.code(), absl::StatusCode::kUnavailable) << status;
  EXPECT_EQ(counts.ok, 0);
  EXPECT_EQ(counts.failed, counts.frames);
  EXPECT_EQ(static_cast<int64_t>(codes.size()), counts.frames);
}

TEST(SceneSenderOptionsTest, StreamRetryAndConnectTimeoutAreValidated) {
  ClientOptions options;
  options.target = "127.0.0.1:1";
  options.connect_timeout_ms = 0;
  EXPECT_EQ(MambaBevClient::Create(options).status().message(),
            "connect_timeout_ms must be positive; was 0");
  options.connect_timeout_ms = 1;
  options.stream_retry.max_attempts = 0;
  EXPECT_EQ(MambaBevClient::Create(options).status().message(),
            "stream_retry.max_attempts must be positive; was 0");
}

TEST(IsBrokenStreamTest, TransportResetsAndUnavailableAreBrokenApplicationErrorsAreNot) {
  EXPECT_TRUE(IsBrokenStream(absl::UnavailableError("connection reset"), std::nullopt));
  EXPECT_TRUE(IsBrokenStream(absl::UnknownError("Stream removed"), std::nullopt));
  EXPECT_TRUE(IsBrokenStream(absl::UnknownError("No status received"), std::nullopt));
  EXPECT_TRUE(IsBrokenStream(absl::InternalError("Received RST_STREAM with error code 2"),
                             std::nullopt));
  EXPECT_TRUE(IsBrokenStream(absl::CancelledError("Cancelled"), std::nullopt));
  EXPECT_TRUE(IsBrokenStream(absl::ResourceExhaustedError("streams"), 100));
  EXPECT_FALSE(IsBrokenStream(absl::ResourceExhaustedError("too large"), std::nullopt));
  EXPECT_FALSE(IsBrokenStream(absl::UnknownError("handler threw"), std::nullopt));
  EXPECT_FALSE(IsBrokenStream(absl::InvalidArgumentError("bad frame"), std::nullopt));
  EXPECT_FALSE(IsBrokenStream(absl::DeadlineExceededError("deadline"), std::nullopt));
}

}  // namespace
}  // namespace mambabev::client
