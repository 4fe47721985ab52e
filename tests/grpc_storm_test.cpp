// Storms against the gRPC service over loopback, with the real core and FakeModel: many streams,
// each on its own channel, sending refused and accepted frames back to back; decoder refusals
// while pipelined; cancels mid-flight; watchers ending; shutdown under load. Each asserts what
// every frame's answer must be, so a lost, duplicated, reordered or corrupted result fails.
//
// These are the tests that see races in the reactors: tests/sanitize builds them again under
// AddressSanitizer + UndefinedBehaviorSanitizer and under ThreadSanitizer (tools/sanitize.sh).
// MAMBABEV_STORM_FRAMES (environment) sets the frames per stream of the refused-frame storm.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <memory>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/client_context.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/channel_arguments.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "server/core/testing/fake_model.h"
#include "server/grpc/convert.h"
#include "tests/test_server.h"

namespace mambabev {
namespace {

using server::FakeModel;
using server::RejectReason;

constexpr int kCameras = 2;
constexpr int kStreams = 8;
constexpr int kOk = 0;
constexpr int kInvalidArgument = static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT);
constexpr int kUnavailable = static_cast<int>(grpc::StatusCode::UNAVAILABLE);
constexpr char kBadIntrinsics[] = "cameras[1].intrinsics: must have 9 values; was 4";

// What one stream got back.
struct StreamOutcome {
  std::vector<v1::FrameResult> results;
  grpc::Status finish;
  int written = 0;  // frames whose Write returned true
};

int StormFrames() {
  const char* env = std::getenv("MAMBABEV_STORM_FRAMES");
  return env != nullptr ? std::max(4, std::atoi(env)) : 400;
}

class GrpcStormTest : public ::testing::Test {
 protected:
  void Start(server::ServerOptions options = StormOptions()) {
    server_ = server::MambaBevServer::Start(options, &observer_).value();
    model_ = testing::AttachFakeModel(*server_, kCameras);
    ASSERT_NE(model_, nullptr);
    client_ = testing::ConnectTo(server_->port());
    model_info_ = client_->GetModelInfo().value();
    base_ = testing::SceneFrame(model_info_, "", 0, false);
    jpeg_base_ = base_;
    for (v1::Camera& camera : *jpeg_base_.mutable_cameras()) {
      const cv::Mat rgb(camera.height(), camera.width(), CV_8UC3, camera.mutable_data()->data());
      cv::Mat bgr;
      cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
      std::vector<uchar> encoded;
      ASSERT_TRUE(cv::imencode(".jpg", bgr, encoded, {cv::IMWRITE_JPEG_QUALITY, 90}));
      camera.set_data(std::string(encoded.begin(), encoded.end()));
      camera.set_encoding(v1::IMAGE_ENCODING_JPEG);
      camera.clear_width();
      camera.clear_height();
    }
  }
  void TearDown() override {
    if (model_ != nullptr) model_->Unblock();
    client_.reset();
    server_.reset();
  }

  // No frame-rate limit (the storms send back to back) and room for every stream's frames.
  static server::ServerOptions StormOptions() {
    server::ServerOptions o = testing::LoopbackOptions(kCameras);
    o.sessions.max_frames_per_second = 0;
    o.batcher.preprocess_threads = 2;
    return o;
  }

  // A stub on a channel of its own (its own TCP connection).
  std::unique_ptr<v1::MambaBEV::Stub> NewStub() const {
    grpc::ChannelArguments args;
    args.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    return v1::MambaBEV::NewStub(grpc::CreateCustomChannel(
        "127.0.0.1:" + std::to_string(server_->port()), grpc::InsecureChannelCredentials(), args));
  }

  // A valid frame of the storm's scenes: the same images every time, its own timestamp; with
  // `jpeg`, its cameras as JPEG files (decoded on the preprocessing pool, not checked at Submit).
  v1::Frame At(int64_t timestamp_us, bool start = false, bool jpeg = false) const {
    v1::Frame f = jpeg ? jpeg_base_ : base_;
    f.set_timestamp_us(timestamp_us);
    f.set_start_of_scene(start);
    return f;
  }

  // Writes every frame back to back on one stream (x-session-id `session`) while a second thread
  // reads; `cancel_after` >= 0 cancels the call once that many results have arrived.
  StreamOutcome Run(v1::MambaBEV::Stub* stub, const std::string& session,
                    const std::vector<v1::Frame>& frames, int cancel_after = -1) const {
    grpc::ClientContext context;
    context.AddMetadata(server::kSessionIdMetadataKey, session);
    auto stream = stub->StreamScene(&context);
    StreamOutcome out;
    std::thread writer([&] {
      for (const v1::Frame& f : frames) {
        if (!stream->Write(f)) break;
        ++out.written;
      }
      stream->WritesDone();
    });
    v1::FrameResult r;
    while (stream->Read(&r)) {
      out.results.push_back(r);
      if (static_cast<int>(out.results.size()) == cancel_after) context.TryCancel();
    }
    writer.join();
    out.finish = stream->Finish();
    return out;
  }

  testing::CountingObserver observer_;  // outlives server_
  std::unique_ptr<server::MambaBevServer> server_;
  FakeModel* model_ = nullptr;
  std::unique_ptr<client::MambaBevClient> client_;
  v1::ModelInfo model_info_;
  v1::Frame base_;
  v1::Frame jpeg_base_;
};

// The outside client's storm: eight streams, each on its own channel, sending back to back a
// mix of frames refused by conversion (4 intrinsics) and accepted ones, timestamps 1 us apart.
TEST_F(GrpcStormTest, RefusedAndAcceptedFramesInterleavedOnEightStreams) {
  Start();
  const int frames_per_stream = StormFrames();
  std::vector<std::vector<bool>> refused(kStreams);
  std::vector<std::vector<v1::Frame>> frames(kStreams);
  std::mt19937 rng(7);
  int refused_total = 0;
  for (int k = 0; k < kStreams; ++k) {
    for (int i = 0; i < frames_per_stream; ++i) {
      v1::Frame f = At(1'000'000 + i, i == 0);
      const bool bad = i > 0 && rng() % 2 == 0;
      if (bad) f.mutable_cameras(kCameras - 1)->mutable_intrinsics()->Truncate(4);
      refused[k].push_back(bad);
      refused_total += bad;
      frames[k].push_back(std::move(f));
    }
  }
  std::vector<StreamOutcome> outcomes(kStreams);
  std::vector<std::thread> threads;
  for (int k = 0; k < kStreams; ++k) {
    threads.emplace_back([&, k] {
      auto stub = NewStub();
      outcomes[k] = Run(stub.get(), "storm-" + std::to_string(k), frames[k]);
    });
  }
  for (std::thread& t : threads) t.join();
  for (int k = 0; k < kStreams; ++k) {
    const StreamOutcome& out = outcomes[k];
    ASSERT_TRUE(out.finish.ok()) << k << ": " << out.finish.error_message();
    ASSERT_EQ(out.results.size(), frames[k].size()) << "stream " << k;
    int64_t next_index = 0;
    for (int i = 0; i < frames_per_stream; ++i) {
      const v1::FrameResult& r = out.results[i];
      ASSERT_EQ(r.timestamp_us(), 1'000'000 + i) << "stream " << k << " result " << i;
      ASSERT_EQ(r.session_id(), "storm-" + std::to_string(k));
      if (refused[k][i]) {
        ASSERT_EQ(r.status().code(), kInvalidArgument) << r.status().message();
        ASSERT_EQ(r.status().message(), kBadIntrinsics);
      } else {
        ASSERT_EQ(r.status().code(), kOk) << "stream " << k << " frame " << i << ": "
                                          << r.status().message();
        ASSERT_EQ(r.frame_index(), next_index++);
        ASSERT_DOUBLE_EQ(r.detections(0).ego_box().center().x(), r.frame_index());
      }
    }
    EXPECT_EQ(client_->DescribeSession("storm-" + std::to_string(k))->frames_processed(),
              next_index);
  }
  // Counted once each, and nothing counted that nobody sent.
  EXPECT_EQ(observer_.rejected(RejectReason::kInvalidFrame), refused_total);
  EXPECT_EQ(observer_.rejected(RejectReason::kStaleTimestamp), 0);
  observer_.AwaitNoStreams();
}

// f0, f1, f2 with cameras[1].data truncated (the decoder refuses it), f2 intact with the same
// timestamp, f3, sent back to back: the refused frame leaves the session untouched, so the
// intact f2 is accepted and f3 follows it with history. On eight streams at once, many rounds.
TEST_F(GrpcStormTest, APipelinedFrameTheDecoderRefusesChangesNothing) {
  Start();
  constexpr int kRounds = 6;
  std::vector<StreamOutcome> outcomes(kStreams);
  std::vector<std::thread> threads;
  for (int k = 0; k < kStreams; ++k) {
    threads.emplace_back([&, k] {
      std::vector<v1::Frame> frames;
      for (int round = 0; round < kRounds; ++round) {
        const int64_t t = 1'000'000 + int64_t{2'000'000} * round;
        frames.push_back(At(t, round == 0, true));
        frames.push_back(At(t + 500'000, false, true));
        v1::Frame truncated = At(t + 1'000'000, false, true);
        std::string* data = truncated.mutable_cameras(1)->mutable_data();
        data->resize(data->size() / 2);
        frames.push_back(std::move(truncated));
        frames.push_back(At(t + 1'000'000, false, true));
        frames.push_back(At(t + 1'500'000, false, true));
      }
      auto stub = NewStub();
      outcomes[k] = Run(stub.get(), "decode-" + std::to_string(k), frames);
    });
  }
  for (std::thread& t : threads) t.join();
  for (int k = 0; k < kStreams; ++k) {
    const StreamOutcome& out = outcomes[k];
    ASSERT_TRUE(out.finish.ok()) << out.finish.error_message();
    ASSERT_EQ(out.results.size(), static_cast<size_t>(5 * kRounds));
    int64_t index = 0;
    for (int i = 0; i < 5 * kRounds; ++i) {
      const v1::FrameResult& r = out.results[i];
      if (i % 5 == 2) {
        ASSERT_EQ(r.status().code(), kInvalidArgument) << "stream " << k << " frame " << i;
        EXPECT_NE(r.status().message().find("cameras[1]"), std::string::npos) << r.status().message();
        continue;
      }
      ASSERT_EQ(r.status().code(), kOk) << "stream " << k << " frame " << i << ": "
                                        << r.status().message();
      ASSERT_EQ(r.frame_index(), index++);
      EXPECT_EQ(r.used_history(), i > 0);  // 0.5 s apart: history all along
    }
  }
  EXPECT_EQ(observer_.rejected(RejectReason::kStaleTimestamp), 0);
}

// Streams cancelled at every point of their life, eight at a time. A result that arrives is OK
// with a frame index past the last one seen (frames already running when the call was cancelled
// still run, unseen), or RESOURCE_EXHAUSTED while the cancelled stream's frames leave the
// session's queue; after the last cancel the session goes on, frame by frame, in a new stream.
TEST_F(GrpcStormTest, CancelsMidFlightOnEightStreams) {
  Start();
  constexpr int kRounds = 8;
  constexpr int kFramesPerRound = 12;
  constexpr int kResourceExhausted = static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED);
  std::vector<std::string> failures(kStreams);
  std::vector<std::thread> threads;
  for (int k = 0; k < kStreams; ++k) {
    threads.emplace_back([&, k] {
      auto stub = NewStub();
      const std::string session = "cancel-" + std::to_string(k);
      int64_t last_index = -1;
      for (int round = 0; round < kRounds; ++round) {
        const bool last = round == kRounds - 1;
        if (last) {  // the cancelled streams' frames have all left
          while (client_->DescribeSession(session)->frames_queued() > 0) {
            absl::SleepFor(absl::Milliseconds(2));
          }
          last_index = client_->DescribeSession(session)->frame_index();
        }
        std::vector<v1::Frame> frames;
        for (int i = 0; i < kFramesPerRound; ++i) {
          frames.push_back(At(1'000'000 + 100'000 * (round * kFramesPerRound + i),
                              round == 0 && i == 0));
        }
        StreamOutcome out = Run(stub.get(), session, frames, last ? -1 : (round * 3 + k) % 7);
        for (const v1::FrameResult& r : out.results) {
          const bool next = r.status().code() == kOk &&
                            (last ? r.frame_index() == last_index + 1 : r.frame_index() > last_index);
          if (!next && (last || r.status().code() != kResourceExhausted)) {
            failures[k] = "round " + std::to_string(round) + ": " + r.ShortDebugString();
            return;
          }
          if (next) last_index = r.frame_index();
        }
        if (last ? !out.finish.ok() || out.results.size() != frames.size()
                 : !out.finish.ok() && out.finish.error_code() != grpc::StatusCode::CANCELLED) {
          failures[k] = "round " + std::to_string(round) + " ended " + out.finish.error_message();
          return;
        }
      }
    });
  }
  for (std::thread& t : threads) t.join();
  for (int k = 0; k < kStreams; ++k) EXPECT_EQ(failures[k], "") << "stream " << k;
  observer_.AwaitNoStreams();
}

// Watchers that come and go (cancelled, or ended by EndSession) while their sessions stream.
TEST_F(GrpcStormTest, WatchersEndingWhileTheirSessionsStream) {
  Start();
  constexpr int kFrames = 40;
  std::vector<StreamOutcome> outcomes(kStreams);
  std::vector<std::thread> threads;
  std::atomic<bool> streaming{true};
  for (int k = 0; k < kStreams; ++k) {
    const std::string session = "watched-" + std::to_string(k);
    v1::Frame start = At(500'000, true);
    start.set_session_id(session);
    ASSERT_TRUE(client_->Detect(start).ok());
    threads.emplace_back([&, k, session] {
      auto stub = NewStub();
      std::vector<v1::Frame> frames;
      for (int i = 0; i < kFrames; ++i) frames.push_back(At(1'000'000 + 100'000 * i));
      outcomes[k] = Run(stub.get(), session, frames);
    });
    threads.emplace_back([&, session] {
      auto stub = NewStub();
      for (int round = 0; streaming.load() && round < 50; ++round) {
        // Each watcher ends by its deadline (a few ms to 20 ms in), by a cancel right after it
        // starts, or with OK if its session ends first.
        grpc::ClientContext context;
        context.set_deadline(absl::ToChronoTime(absl::Now() + absl::Milliseconds(1 + round % 5 * 5)));
        v1::WatchRequest request;
        request.set_session_id(session);
        request.set_buffer_size(1 + round % 3);
        auto reader = stub->WatchSession(&context, request);
        if (round % 3 == 0) context.TryCancel();
        v1::WatchEvent event;
        while (reader->Read(&event)) {
        }
        const grpc::Status status = reader->Finish();
        EXPECT_TRUE(status.ok() || status.error_code() == grpc::StatusCode::CANCELLED ||
                    status.error_code() == grpc::StatusCode::DEADLINE_EXCEEDED)
            << status.error_message();
      }
    });
  }
  for (int k = 0; k < kStreams; ++k) threads[2 * k].join();
  streaming.store(false);
  for (int k = 0; k < kStreams; ++k) threads[2 * k + 1].join();
  for (int k = 0; k < kStreams; ++k) {
    ASSERT_TRUE(outcomes[k].finish.ok()) << outcomes[k].finish.error_message();
    ASSERT_EQ(outcomes[k].results.size(), static_cast<size_t>(kFrames));
    for (int i = 0; i < kFrames; ++i) {
      ASSERT_EQ(outcomes[k].results[i].status().code(), kOk);
      ASSERT_EQ(outcomes[k].results[i].frame_index(), i + 1);
    }
  }
}

// Shutdown while eight streams send refused and accepted frames: every stream gets, in order,
// one answer for each of a prefix of its frames: no OK after the first UNAVAILABLE, every refused
// frame INVALID_ARGUMENT; then the stream ends UNAVAILABLE or CANCELLED (or OK if it finished).
TEST_F(GrpcStormTest, ShutdownUnderLoadAnswersEveryReadFrameOnceInOrder) {
  Start();
  constexpr int kFrames = 400;
  std::vector<StreamOutcome> outcomes(kStreams);
  std::vector<std::vector<bool>> refused(kStreams, std::vector<bool>(kFrames));
  std::vector<std::thread> threads;
  for (int k = 0; k < kStreams; ++k) {
    threads.emplace_back([&, k] {
      std::vector<v1::Frame> frames;
      for (int i = 0; i < kFrames; ++i) {
        frames.push_back(At(1'000'000 + i, i == 0));
        refused[k][i] = i % 5 == 3;
        if (refused[k][i]) frames.back().mutable_cameras(1)->mutable_intrinsics()->Truncate(4);
      }
      auto stub = NewStub();
      outcomes[k] = Run(stub.get(), "shutdown-" + std::to_string(k), frames);
    });
  }
  absl::SleepFor(absl::Milliseconds(150));  // the streams are under way
  server_->Shutdown(absl::Now() + absl::Milliseconds(200));
  for (std::thread& t : threads) t.join();
  for (int k = 0; k < kStreams; ++k) {
    const StreamOutcome& out = outcomes[k];
    ASSERT_LE(out.results.size(), static_cast<size_t>(out.written));
    bool unavailable_seen = false;
    int64_t next_index = 0;
    for (size_t i = 0; i < out.results.size(); ++i) {
      const v1::FrameResult& r = out.results[i];
      ASSERT_EQ(r.timestamp_us(), 1'000'000 + static_cast<int64_t>(i)) << "stream " << k;
      if (refused[k][i]) {
        ASSERT_EQ(r.status().code(), kInvalidArgument) << r.status().message();
      } else if (r.status().code() == kUnavailable) {
        unavailable_seen = true;
      } else {
        ASSERT_FALSE(unavailable_seen) << "an OK result after UNAVAILABLE, stream " << k;
        ASSERT_EQ(r.status().code(), kOk) << r.status().message();
        ASSERT_EQ(r.frame_index(), next_index++);
      }
    }
    // A stream cut short ends UNAVAILABLE, or CANCELLED where the server's shutdown ended the
    // call while the client was still sending (seen under ASan's timing); either way what it
    // received is the in-order prefix checked above.
    if (out.results.size() < static_cast<size_t>(kFrames)) {
      EXPECT_TRUE(out.finish.error_code() == grpc::StatusCode::UNAVAILABLE ||
                  out.finish.error_code() == grpc::StatusCode::CANCELLED)
          << out.finish.error_code() << " " << out.finish.error_message();
    }
  }
}

}  // namespace
}  // namespace mambabev
