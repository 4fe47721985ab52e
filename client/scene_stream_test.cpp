#include "client/scene_stream.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server.h>
#include <grpcpp/server_builder.h>

#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"

namespace mambabev::client {
namespace {

// A StreamScene server that reads frames as fast as they come and holds its answers until
// `hold` frames are unanswered (or the client has half-closed): it answers the oldest then,
// after a pause in which a client sending beyond its window would be read further. So a client
// that keeps at most `hold` frames unanswered still progresses, and one that sends beyond it
// shows up as more than `hold` frames read ahead of the results written.
class WindowProbeService final : public v1::MambaBEV::Service {
 public:
  explicit WindowProbeService(int hold) : hold_(hold) {}

  // The most frames read and not yet answered, seen each time a frame was read.
  int max_unanswered() {
    absl::MutexLock lock(&mu_);
    return max_unanswered_;
  }

  grpc::Status StreamScene(grpc::ServerContext* context,
                           grpc::ServerReaderWriter<v1::FrameResult, v1::Frame>* stream) override {
    std::thread reader([this, stream] {
      v1::Frame frame;
      while (stream->Read(&frame)) {
        absl::MutexLock lock(&mu_);
        timestamps_.push_back(frame.timestamp_us());
        max_unanswered_ = std::max(max_unanswered_, Unanswered());
      }
      absl::MutexLock lock(&mu_);
      reads_done_ = true;
    });
    for (;;) {
      {
        absl::MutexLock lock(&mu_);
        mu_.Await(absl::Condition(this, &WindowProbeService::MayAnswer));
      }
      absl::SleepFor(absl::Milliseconds(2));
      v1::FrameResult result;
      {
        absl::MutexLock lock(&mu_);
        if (Unanswered() == 0) break;  // reads done, every frame answered
        result.set_timestamp_us(timestamps_[answered_]);
        result.set_frame_index(answered_);
        ++answered_;  // before the write: the client cannot have read more than this
      }
      if (!stream->Write(result)) break;
    }
    reader.join();
    return context->IsCancelled() ? grpc::Status::CANCELLED : grpc::Status::OK;
  }

 private:
  int Unanswered() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return static_cast<int>(timestamps_.size()) - answered_;
  }
  bool MayAnswer() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return Unanswered() >= hold_ || reads_done_;
  }

  const int hold_;
  absl::Mutex mu_;
  std::vector<int64_t> timestamps_ ABSL_GUARDED_BY(mu_);  // of the frames read, in order
  int answered_ ABSL_GUARDED_BY(mu_) = 0;
  int max_unanswered_ ABSL_GUARDED_BY(mu_) = 0;
  bool reads_done_ ABSL_GUARDED_BY(mu_) = false;
};

constexpr int kFrames = 20;

class SceneStreamWindowTest : public ::testing::Test {
 protected:
  // A server holding its answers until `window` frames are unanswered, and a client with that
  // window (the client's default when `window` is 0).
  void Start(int window) {
    ClientOptions options;
    if (window > 0) options.stream_window_frames = window;
    service_ = std::make_unique<WindowProbeService>(options.stream_window_frames);
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(service_.get());
    server_ = builder.BuildAndStart();
    ASSERT_NE(port, 0);
    options.target = "127.0.0.1:" + std::to_string(port);
    options.stream_timeout_ms = 20'000;  // a client stuck below its window fails, not hangs
    client_ = MambaBevClient::Create(options).value();
  }
  void TearDown() override {
    if (server_ != nullptr) server_->Shutdown();
  }

  static v1::Frame FrameAt(int i) {
    v1::Frame frame;
    frame.set_timestamp_us(1'000 * i);
    return frame;
  }
  static void ExpectEveryResultInOrder(const std::vector<v1::FrameResult>& results) {
    ASSERT_EQ(results.size(), static_cast<size_t>(kFrames));
    for (int i = 0; i < kFrames; ++i) EXPECT_EQ(results[i].timestamp_us(), 1'000 * i);
  }

  std::unique_ptr<WindowProbeService> service_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<MambaBevClient> client_;
};

TEST(SceneStreamOptionsTest, TheWindowDefaultsToTheServersInFlightDefaultAndMustBePositive) {
  ClientOptions options;
  EXPECT_EQ(options.stream_window_frames, 4);
  options.target = "127.0.0.1:1";
  options.stream_window_frames = 0;
  EXPECT_EQ(MambaBevClient::Create(options).status().message(),
            "stream_window_frames must be positive; was 0");
}

// One thread sends every frame before reading any result: Send itself reads the results that
// free the window, and Read then returns them in order.
TEST_F(SceneStreamWindowTest, OneThreadSendingAheadKeepsAtMostTheWindowUnanswered) {
  Start(0);
  SceneStream stream(client_.get(), "windowed");
  for (int i = 0; i < kFrames; ++i) ASSERT_TRUE(stream.Send(FrameAt(i)));
  stream.CloseSend();
  std::vector<v1::FrameResult> results;
  for (v1::FrameResult r; stream.Read(&r);) results.push_back(r);
  EXPECT_TRUE(stream.Finish().ok());
  ExpectEveryResultInOrder(results);
  EXPECT_EQ(service_->max_unanswered(), 4);
}

// A writer thread and a reader thread: Send waits for the reader's results.
TEST_F(SceneStreamWindowTest, AWriterBesideAReaderKeepsAtMostTheWindowUnanswered) {
  Start(2);
  SceneStream stream(client_.get(), "windowed");
  std::thread writer([&] {
    for (int i = 0; i < kFrames; ++i) {
      if (!stream.Send(FrameAt(i))) break;
    }
    stream.CloseSend();
  });
  std::vector<v1::FrameResult> results;
  for (v1::FrameResult r; stream.Read(&r);) results.push_back(r);
  writer.join();
  EXPECT_TRUE(stream.Finish().ok());
  ExpectEveryResultInOrder(results);
  EXPECT_EQ(service_->max_unanswered(), 2);
}

// A Send waiting for the window returns false once the call ends.
TEST_F(SceneStreamWindowTest, ASendWaitingForTheWindowReturnsFalseWhenTheCallIsCancelled) {
  Start(8);  // the server answers nothing while the client holds fewer than 8 frames
  ClientOptions options = client_->options();
  options.stream_window_frames = 1;
  std::unique_ptr<MambaBevClient> narrow = MambaBevClient::Create(options).value();
  SceneStream stream(narrow.get(), "stuck");
  ASSERT_TRUE(stream.Send(FrameAt(0)));
  std::thread canceller([&] { stream.Cancel(); });
  EXPECT_FALSE(stream.Send(FrameAt(1)));  // would wait forever for frame 0's result
  canceller.join();
  v1::FrameResult r;
  EXPECT_FALSE(stream.Read(&r));
  EXPECT_EQ(stream.Finish().code(), absl::StatusCode::kCancelled);
}

}  // namespace
}  // namespace mambabev::client
