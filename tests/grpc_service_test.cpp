// The gRPC service end to end over loopback, with the real core and FakeModel (fast,
// deterministic: see server/core/testing/fake_model.h for its outputs).
#include <gtest/gtest.h>

#include <atomic>
#include <cstdio>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/client_context.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/channel_arguments.h>

#include "absl/synchronization/mutex.h"
#include "absl/synchronization/notification.h"
#include "absl/time/clock.h"
#include "client/scene_stream.h"
#include "server/core/testing/fake_model.h"
#include "server/grpc/convert.h"
#include "tests/test_server.h"

namespace mambabev {
namespace {

using server::FakeModel;

constexpr int kCameras = 2;
constexpr int kInvalidArgument = static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT);
constexpr int kUnavailable = static_cast<int>(grpc::StatusCode::UNAVAILABLE);

class GrpcServiceTest : public ::testing::Test {
 protected:
  void Start(server::ServerOptions options = testing::LoopbackOptions(kCameras)) {
    server_ = server::MambaBevServer::Start(options, &streams_).value();
    model_ = testing::AttachFakeModel(*server_, kCameras);
    ASSERT_NE(model_, nullptr);
    client_ = testing::ConnectTo(server_->port());
    model_info_ = client_->GetModelInfo().value();
  }
  void TearDown() override {
    if (model_ != nullptr) model_->Unblock();
    client_.reset();
    server_.reset();
  }

  v1::Frame Frame(const std::string& session, int index, bool start = false) {
    return testing::SceneFrame(model_info_, session, index, start);
  }

  // Streams `frames` from a writer thread while reading every result.
  std::vector<v1::FrameResult> StreamAll(const std::string& session, std::vector<v1::Frame> frames,
                                         absl::Status* finish) {
    client::SceneStream stream(client_.get(), session);
    std::thread writer([&] {
      for (v1::Frame& f : frames) {
        if (!stream.Send(std::move(f))) break;
      }
      stream.CloseSend();
    });
    std::vector<v1::FrameResult> results;
    v1::FrameResult r;
    while (stream.Read(&r)) results.push_back(r);
    writer.join();
    *finish = stream.Finish();
    return results;
  }

  // Returns once the batcher has begun draining: a frame of `session` with a timestamp the
  // session has already passed is refused OUT_OF_RANGE before then and UNAVAILABLE from then on
  // (admission checks draining first); it is never admitted.
  void AwaitBatcherDraining(const std::string& session) {
    const server::FrameRequest stale = server::FrameFromProto(Frame(session, 0), "", "").value();
    auto never_called = [](absl::StatusOr<server::FrameResult>) {
      ADD_FAILURE() << "the stale frame was admitted";
    };
    while (!absl::IsUnavailable(server_->batcher()->Submit(stale, never_called))) {
      absl::SleepFor(absl::Milliseconds(1));
    }
  }

  testing::CountingObserver streams_;  // outlives server_
  std::unique_ptr<server::MambaBevServer> server_;
  FakeModel* model_ = nullptr;
  std::unique_ptr<client::MambaBevClient> client_;
  v1::ModelInfo model_info_;
};

TEST_F(GrpcServiceTest, StreamAnswersEveryFrameInOrder) {
  Start();
  constexpr int kFrames = 10;  // more than max_frames_in_flight_per_stream (4)
  std::vector<v1::Frame> frames;
  for (int i = 0; i < kFrames; ++i) frames.push_back(Frame("", i, i == 0));
  absl::Status finish;
  std::vector<v1::FrameResult> results = StreamAll("scene-a", std::move(frames), &finish);
  EXPECT_TRUE(finish.ok()) << finish;
  ASSERT_EQ(results.size(), static_cast<size_t>(kFrames));
  for (int i = 0; i < kFrames; ++i) {
    const v1::FrameResult& r = results[i];
    ASSERT_EQ(r.status().code(), 0) << r.status().message();
    EXPECT_EQ(r.session_id(), "scene-a");
    EXPECT_EQ(r.frame_index(), i);
    EXPECT_EQ(r.timestamp_us(), 1'000'000 + 500'000 * i);
    EXPECT_EQ(r.used_history(), i > 0);
    EXPECT_EQ(r.batch_size(), 1);
    ASSERT_EQ(r.detections_size(), 2);
    // FakeModel: the car's x is the frame index, its y whether history was used.
    EXPECT_DOUBLE_EQ(r.detections(0).ego_box().center().x(), i);
    EXPECT_DOUBLE_EQ(r.detections(0).ego_box().center().y(), i > 0 ? 1.0 : 0.0);
    EXPECT_EQ(r.detections(0).class_name(), "car");
    EXPECT_GE(r.timings().total_us(), r.timings().inference_us());
  }
}

TEST_F(GrpcServiceTest, BadFrameMidStreamGetsItsErrorAndTheSceneGoesOn) {
  Start();
  std::vector<v1::Frame> frames = {Frame("", 0, true), Frame("", 1), Frame("", 2), Frame("", 3)};
  frames[2].mutable_cameras(1)->mutable_intrinsics()->Truncate(4);
  absl::Status finish;
  std::vector<v1::FrameResult> results = StreamAll("scene-b", std::move(frames), &finish);
  EXPECT_TRUE(finish.ok()) << finish;
  ASSERT_EQ(results.size(), 4u);
  EXPECT_EQ(results[1].frame_index(), 1);
  EXPECT_EQ(results[2].status().code(), kInvalidArgument);
  EXPECT_EQ(results[2].status().message(), "cameras[1].intrinsics: must have 9 values; was 4");
  EXPECT_EQ(results[2].timestamp_us(), 2'000'000);
  EXPECT_EQ(results[2].session_id(), "scene-b");
  // The refused frame left the state alone: the next frame is the scene's third, with history.
  EXPECT_EQ(results[3].status().code(), 0) << results[3].status().message();
  EXPECT_EQ(results[3].frame_index(), 2);
  EXPECT_TRUE(results[3].used_history());
}

TEST_F(GrpcServiceTest, StreamRefusesAFrameOfAnotherSession) {
  Start();
  grpc::ClientContext context;  // no x-session-id: the frames name their sessions
  auto stream = client_->stub()->StreamScene(&context);
  ASSERT_TRUE(stream->Write(Frame("first", 0, true)));
  ASSERT_TRUE(stream->Write(Frame("second", 0, true)));
  stream->WritesDone();
  std::vector<v1::FrameResult> results;
  v1::FrameResult r;
  while (stream->Read(&r)) results.push_back(r);
  EXPECT_TRUE(stream->Finish().ok());
  ASSERT_EQ(results.size(), 2u);
  EXPECT_EQ(results[0].status().code(), 0);
  EXPECT_EQ(results[1].status().code(), kInvalidArgument);
  EXPECT_EQ(results[1].status().message(),
            "session_id: this stream carries session \"first\"; the frame names \"second\" (one "
            "stream per scene)");
  EXPECT_EQ(client_->DescribeSession("second").status().code(), absl::StatusCode::kNotFound);
}

// x-session-id metadata names the session of a frame or query whose session_id is empty; when
// both are set and differ, the frame or query is refused INVALID_ARGUMENT, whichever the call.
TEST_F(GrpcServiceTest, SessionIdOfTheMessageAndTheMetadataMustAgree) {
  Start();
  const std::string differs =
      "session_id: \"other\" differs from x-session-id metadata \"named\"";
  grpc::ClientContext stream_context;
  stream_context.AddMetadata(server::kSessionIdMetadataKey, "named");
  auto stream = client_->stub()->StreamScene(&stream_context);
  for (const v1::Frame& frame :
       {Frame("", 0, true), Frame("named", 1), Frame("other", 2), Frame("", 2)}) {
    ASSERT_TRUE(stream->Write(frame));
  }
  stream->WritesDone();
  std::vector<v1::FrameResult> results;
  v1::FrameResult r;
  while (stream->Read(&r)) results.push_back(r);
  EXPECT_TRUE(stream->Finish().ok());
  ASSERT_EQ(results.size(), 4u);
  for (int i : {0, 1, 3}) {
    EXPECT_EQ(results[i].status().code(), 0) << results[i].status().message();
    EXPECT_EQ(results[i].session_id(), "named");
  }
  EXPECT_EQ(results[3].frame_index(), 2);  // the refused frame changed nothing
  EXPECT_EQ(results[2].status().code(), kInvalidArgument);
  EXPECT_EQ(results[2].status().message(), differs);

  grpc::ClientContext detect_context;
  detect_context.AddMetadata(server::kSessionIdMetadataKey, "named");
  v1::FrameResult detected;
  const grpc::Status detect =
      client_->stub()->Detect(&detect_context, Frame("other", 3), &detected);
  EXPECT_EQ(detect.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(detect.error_message(), differs);

  auto describe = [this](const std::string& in_request, v1::SessionInfo* info) {
    grpc::ClientContext context;
    context.AddMetadata(server::kSessionIdMetadataKey, "named");
    v1::DescribeSessionRequest request;
    request.set_session_id(in_request);
    return client_->stub()->DescribeSession(&context, request, info);
  };
  v1::SessionInfo info;
  const grpc::Status mismatched = describe("other", &info);
  EXPECT_EQ(mismatched.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(mismatched.error_message(), differs);
  ASSERT_TRUE(describe("", &info).ok());
  EXPECT_EQ(info.session_id(), "named");
  EXPECT_EQ(info.frames_processed(), 3);
  EXPECT_EQ(client_->DescribeSession("other").status().code(), absl::StatusCode::kNotFound);
}

TEST_F(GrpcServiceTest, UnknownSessionWithoutStartIsFailedPreconditionNamingTheFix) {
  Start();
  absl::StatusOr<v1::FrameResult> result = client_->Detect(Frame("never-started", 0, false));
  ASSERT_EQ(result.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(result.status().message().find("start_of_scene"), std::string::npos)
      << result.status().message();
}

TEST_F(GrpcServiceTest, DetectKeepsStateAndGetLatestReturnsTheLastResult) {
  Start();
  ASSERT_TRUE(client_->Detect(Frame("unary", 0, true)).ok());
  absl::StatusOr<v1::FrameResult> second = client_->Detect(Frame("unary", 1));
  ASSERT_TRUE(second.ok()) << second.status();
  EXPECT_EQ(second->frame_index(), 1);
  EXPECT_TRUE(second->used_history());
  absl::StatusOr<v1::FrameResult> latest = client_->GetLatest("unary");
  ASSERT_TRUE(latest.ok()) << latest.status();
  EXPECT_EQ(latest->frame_index(), 1);
  EXPECT_EQ(latest->timestamp_us(), 1'500'000);
  EXPECT_EQ(latest->detections_size(), 2);
  EXPECT_EQ(client_->GetLatest("nobody").status().code(), absl::StatusCode::kNotFound);
  // A stale timestamp is refused and changes nothing.
  EXPECT_EQ(client_->Detect(Frame("unary", 1)).status().code(), absl::StatusCode::kOutOfRange);
  EXPECT_EQ(client_->Detect(Frame("unary", 2))->frame_index(), 2);
}

TEST_F(GrpcServiceTest, ListDescribeAndEndSessions) {
  Start();
  ASSERT_TRUE(client_->Detect(Frame("s2", 0, true)).ok());
  ASSERT_TRUE(client_->Detect(Frame("s1", 0, true)).ok());
  ASSERT_TRUE(client_->Detect(Frame("s1", 1)).ok());
  absl::StatusOr<v1::ListSessionsResponse> list = client_->ListSessions();
  ASSERT_TRUE(list.ok()) << list.status();
  ASSERT_EQ(list->sessions_size(), 2);
  EXPECT_EQ(list->sessions(0).session_id(), "s1");
  EXPECT_EQ(list->sessions(0).frames_processed(), 2);
  EXPECT_EQ(list->sessions(1).session_id(), "s2");
  EXPECT_EQ(list->sessions(1).frames_processed(), 1);
  absl::StatusOr<v1::SessionInfo> info = client_->DescribeSession("s1");
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->last_timestamp_us(), 1'500'000);
  EXPECT_EQ(info->frame_index(), 1);
  EXPECT_TRUE(info->has_history());
  EXPECT_EQ(info->state_bytes(), model_info_.state_bytes_per_session());
  absl::StatusOr<v1::SessionInfo> ended = client_->EndSession("s1");
  ASSERT_TRUE(ended.ok()) << ended.status();
  EXPECT_EQ(ended->frames_processed(), 2);
  EXPECT_EQ(client_->DescribeSession("s1").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->EndSession("s1").status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->Detect(Frame("s1", 2)).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(client_->ListSessions()->sessions_size(), 1);
  EXPECT_EQ(client_->DescribeSession("bad id").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(GrpcServiceTest, ModelInfoAndHealth) {
  Start();
  EXPECT_EQ(model_info_.preset(), "small");
  EXPECT_EQ(model_info_.num_cameras(), kCameras);
  ASSERT_EQ(model_info_.camera_names_size(), kCameras);
  EXPECT_EQ(model_info_.camera_names(1), "CAM_FRONT_RIGHT");
  EXPECT_EQ(model_info_.class_names_size(), 10);
  EXPECT_EQ(model_info_.bev_h(), 20);
  EXPECT_EQ(model_info_.content_width(), 224);
  EXPECT_EQ(model_info_.weights_id(), "fake-weights");
  EXPECT_FALSE(model_info_.random_weights());
  EXPECT_EQ(model_info_.max_batch_size(), 4);
  EXPECT_DOUBLE_EQ(model_info_.range_max().x(), 51.2f);
  EXPECT_TRUE(client_->CheckHealth().value());
  EXPECT_TRUE(client_->CheckHealth("mambabev.v1.MambaBEV").value());
}

TEST_F(GrpcServiceTest, ServesUnavailableAndNotServingUntilTheModelIsAttached) {
  server_ = server::MambaBevServer::Start(testing::LoopbackOptions(kCameras)).value();
  client_ = testing::ConnectTo(server_->port());
  EXPECT_FALSE(client_->CheckHealth().value());
  absl::StatusOr<v1::ModelInfo> info = client_->GetModelInfo();
  EXPECT_EQ(info.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(info.status().message(), "the model is loading; retry shortly");
}

// A watcher: Start reads the first event (`first`, the live one) on the calling thread, then
// collects the others on a thread of its own, optionally once `go` is notified.
struct Watcher {
  grpc::ClientContext context;
  std::unique_ptr<grpc::ClientReader<v1::WatchEvent>> reader;
  v1::WatchEvent first;
  bool has_first = false;
  std::vector<v1::WatchEvent> events;  // after the first
  grpc::Status status;
  std::thread thread;

  void Start(v1::MambaBEV::Stub* stub, const std::string& session, int buffer,
             absl::Notification* go = nullptr) {
    v1::WatchRequest request;
    request.set_session_id(session);
    request.set_buffer_size(buffer);
    reader = stub->WatchSession(&context, request);
    has_first = reader->Read(&first);
    thread = std::thread([this, go] {
      if (go != nullptr) go->WaitForNotification();
      v1::WatchEvent event;
      while (has_first && reader->Read(&event)) events.push_back(event);
      status = reader->Finish();
    });
  }
  // The live event's latest frame index; -1 when it carried none.
  int64_t LiveIndex() const {
    return first.live().has_latest() ? first.live().latest().frame_index() : -1;
  }
};

// The first event says the subscription is live, before the session has any result: a watcher
// needs no sleep before it sends frames.
TEST_F(GrpcServiceTest, AWatchersFirstEventIsLiveBeforeTheSessionHasAResult) {
  Start();
  model_->Block();
  std::thread first_frame([this] { EXPECT_TRUE(client_->Detect(Frame("fresh", 0, true)).ok()); });
  model_->WaitForCalls(1);  // the session exists; its first frame runs, held
  Watcher watcher;
  watcher.Start(client_->stub(), "fresh", 0);
  EXPECT_TRUE(watcher.has_first);
  EXPECT_TRUE(watcher.first.has_live());
  EXPECT_FALSE(watcher.first.live().has_latest());
  EXPECT_EQ(watcher.first.dropped(), 0);
  model_->Unblock();
  first_frame.join();
  ASSERT_TRUE(client_->EndSession("fresh").ok());
  watcher.thread.join();
  EXPECT_TRUE(watcher.status.ok()) << watcher.status.error_message();
  ASSERT_EQ(watcher.events.size(), 1u);
  ASSERT_TRUE(watcher.events[0].has_result());
  EXPECT_EQ(watcher.events[0].result().frame_index(), 0);
}

// After N frames a new watcher's live event carries frame N-1's result, and frame N's result
// follows exactly once.
TEST_F(GrpcServiceTest, AWatchersLiveEventCarriesTheLatestResultAndTheNextFollowsOnce) {
  Start();
  constexpr int kFrames = 3;
  for (int i = 0; i < kFrames; ++i) ASSERT_TRUE(client_->Detect(Frame("seen", i, i == 0)).ok());
  Watcher watcher;
  watcher.Start(client_->stub(), "seen", 0);
  EXPECT_TRUE(watcher.has_first);
  EXPECT_TRUE(watcher.first.has_live());
  EXPECT_TRUE(watcher.first.live().has_latest());
  const v1::FrameResult& latest = watcher.first.live().latest();
  EXPECT_EQ(latest.frame_index(), kFrames - 1);
  EXPECT_EQ(latest.timestamp_us(), Frame("", kFrames - 1).timestamp_us());
  EXPECT_EQ(latest.session_id(), "seen");
  EXPECT_EQ(latest.detections_size(), 2);
  EXPECT_EQ(latest.SerializeAsString(), client_->GetLatest("seen")->SerializeAsString());
  ASSERT_TRUE(client_->Detect(Frame("seen", kFrames)).ok());
  ASSERT_TRUE(client_->EndSession("seen").ok());
  watcher.thread.join();
  EXPECT_TRUE(watcher.status.ok()) << watcher.status.error_message();
  ASSERT_EQ(watcher.events.size(), 1u);
  ASSERT_TRUE(watcher.events[0].has_result());
  EXPECT_EQ(watcher.events[0].result().frame_index(), kFrames);
  EXPECT_EQ(watcher.events[0].dropped(), 0);
}

// Watchers that start while a stream's results arrive: each one's events continue exactly where
// its live event's result left off, none missing and none twice, whenever it started.
TEST_F(GrpcServiceTest, WatchersStartingWhileResultsArriveMissNoneAndRepeatNone) {
  Start();
  constexpr int kFrames = 40;
  constexpr int kWatchers = 12;
  ASSERT_TRUE(client_->Detect(Frame("busy", 0, true)).ok());
  std::vector<v1::Frame> frames;
  for (int i = 1; i < kFrames; ++i) frames.push_back(Frame("", i));
  absl::Status finish;
  std::thread streamer([&] { StreamAll("busy", std::move(frames), &finish); });
  std::vector<std::unique_ptr<Watcher>> watchers;
  for (int w = 0; w < kWatchers; ++w) {
    watchers.push_back(std::make_unique<Watcher>());
    watchers.back()->Start(client_->stub(), "busy", 1024);
  }
  streamer.join();
  EXPECT_TRUE(finish.ok()) << finish;
  EXPECT_TRUE(client_->EndSession("busy").ok());
  for (auto& watcher : watchers) watcher->thread.join();
  int mid_stream = 0;
  for (auto& watcher : watchers) {
    EXPECT_TRUE(watcher->status.ok()) << watcher->status.error_message();
    ASSERT_TRUE(watcher->has_first && watcher->first.has_live());
    mid_stream += watcher->LiveIndex() < kFrames - 1 ? 1 : 0;
    int64_t expected = watcher->LiveIndex() + 1;
    EXPECT_GE(expected, 1);  // frame 0 ran before any watcher started
    for (const v1::WatchEvent& e : watcher->events) {
      ASSERT_TRUE(e.has_result());
      EXPECT_EQ(e.result().frame_index(), expected);
      EXPECT_EQ(e.dropped(), 0);
      ++expected;
    }
    EXPECT_EQ(expected, kFrames);
  }
  std::printf("%d of %d watchers started while the stream's results arrived\n", mid_stream,
              kWatchers);
}

TEST_F(GrpcServiceTest, WatchersGetEveryResultOrCountWhatTheyMissed) {
  Start();
  constexpr int kFrames = 40;
  ASSERT_TRUE(client_->Detect(Frame("watched", 0, true)).ok());
  // The slow watcher's channel advertises a tiny receive window, so the server's writes to it
  // stall while it does not read and its buffer of 2 overflows.
  auto slow_stub = testing::TinyWindowStub(server_->port());
  Watcher fast, slow;
  absl::Notification go;
  fast.Start(client_->stub(), "watched", 0);
  slow.Start(slow_stub.get(), "watched", 2, &go);
  for (const Watcher* w : {&fast, &slow}) {
    EXPECT_TRUE(w->has_first && w->first.has_live());
    EXPECT_EQ(w->LiveIndex(), 0);  // frame 0's result, never counted as dropped
  }
  for (int i = 1; i <= kFrames; ++i) ASSERT_TRUE(client_->Detect(Frame("watched", i)).ok());
  go.Notify();
  ASSERT_TRUE(client_->EndSession("watched").ok());  // ends both watch streams with OK
  fast.thread.join();
  slow.thread.join();
  EXPECT_TRUE(fast.status.ok()) << fast.status.error_message();
  EXPECT_TRUE(slow.status.ok()) << slow.status.error_message();
  ASSERT_EQ(fast.events.size(), static_cast<size_t>(kFrames));
  for (int i = 0; i < kFrames; ++i) {
    EXPECT_EQ(fast.events[i].result().frame_index(), i + 1);
    EXPECT_EQ(fast.events[i].dropped(), 0);
  }
  int64_t received = 0, dropped = 0, last_index = 0;
  for (const v1::WatchEvent& e : slow.events) {
    EXPECT_GT(e.result().frame_index(), last_index);
    // What was missed is exactly the gap since the previous event.
    EXPECT_EQ(e.result().frame_index() - last_index - 1, e.dropped());
    last_index = e.result().frame_index();
    ++received;
    dropped += e.dropped();
  }
  EXPECT_EQ(received + dropped, kFrames);
  EXPECT_GT(dropped, 0);
  EXPECT_EQ(last_index, kFrames);  // the newest results are the ones kept
}

TEST_F(GrpcServiceTest, WatchOfUnknownSessionIsNotFound) {
  Start();
  Watcher watcher;
  watcher.Start(client_->stub(), "ghost", 0);
  watcher.thread.join();
  EXPECT_EQ(watcher.status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_FALSE(watcher.has_first);  // no live event
  EXPECT_TRUE(watcher.events.empty());
}

// For absl::Condition: *count >= target, with (count, target).
bool AtLeast(std::pair<int*, int>* count_and_target) {
  return *count_and_target->first >= count_and_target->second;
}

TEST_F(GrpcServiceTest, OverloadIsResourceExhaustedWithARetryHintAndAcceptedFramesFinish) {
  server::ServerOptions options = testing::LoopbackOptions(kCameras);
  options.batcher.max_batch_size = 1;
  options.batcher.max_queued_frames = 2;
  Start(options);
  model_->Block();
  struct Call {
    grpc::ClientContext context;
    v1::Frame frame;
    v1::FrameResult result;
    grpc::Status status;
    bool done = false;
  };
  absl::Mutex mu;
  int completed = 0;
  constexpr int kCalls = 6;
  std::vector<std::unique_ptr<Call>> calls;
  for (int i = 0; i < kCalls; ++i) {
    calls.push_back(std::make_unique<Call>());
    Call* c = calls.back().get();
    c->frame = Frame("load-" + std::to_string(i), 0, true);
    client_->stub()->async()->Detect(&c->context, &c->frame, &c->result,
                                     [c, &mu, &completed](grpc::Status s) {
                                       absl::MutexLock lock(&mu);
                                       c->status = std::move(s);
                                       c->done = true;
                                       ++completed;
                                     });
    if (i == 0) model_->WaitForCalls(1);  // the worker now holds frame 0 in a blocked batch
  }
  // Two of the other five fill the queue (max_queued_frames = 2); three are refused at once.
  std::pair<int*, int> three(&completed, 3);
  {
    absl::MutexLock lock(&mu);
    mu.Await(absl::Condition(&AtLeast, &three));
    for (const auto& c : calls) {
      if (!c->done) continue;
      EXPECT_EQ(c->status.error_code(), grpc::StatusCode::RESOURCE_EXHAUSTED)
          << c->status.error_message();
      const auto& trailers = c->context.GetServerTrailingMetadata();
      auto hint = trailers.find("retry-delay-ms");
      ASSERT_NE(hint, trailers.end());
      EXPECT_EQ(std::string(hint->second.data(), hint->second.size()), "100");
    }
    EXPECT_FALSE(calls[0]->done);
  }
  model_->Unblock();
  std::pair<int*, int> all(&completed, kCalls);
  absl::MutexLock lock(&mu);
  mu.Await(absl::Condition(&AtLeast, &all));
  int ok = 0;
  for (int i = 0; i < kCalls; ++i) {
    if (!calls[i]->status.ok()) continue;
    ++ok;
    EXPECT_EQ(calls[i]->result.session_id(), "load-" + std::to_string(i));
  }
  EXPECT_EQ(ok, 3);
  EXPECT_TRUE(calls[0]->status.ok());
}

TEST_F(GrpcServiceTest, ShutdownAnswersEveryAcceptedFrameThenEndsStreamsUnavailable) {
  Start();
  model_->Block();
  client::SceneStream stream(client_.get(), "draining");
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(stream.Send(Frame("", i, i == 0)));
  model_->WaitForCalls(1);  // frame 0 runs (blocked); frames 1 and 2 wait behind it
  while (client_->DescribeSession("draining")->frames_queued() < 3) {
    absl::SleepFor(absl::Milliseconds(5));  // until the server has admitted all three
  }
  // A drain deadline already past: Drain cancels the waiting frames in the critical section
  // that starts it, so once it has begun no waiting frame can start, whenever the thread runs.
  std::thread shutdown([this] { server_->Shutdown(absl::InfinitePast()); });
  AwaitBatcherDraining("draining");
  model_->Unblock();
  std::vector<v1::FrameResult> results;
  v1::FrameResult r;
  while (stream.Read(&r)) results.push_back(r);
  const absl::Status finish = stream.Finish();
  shutdown.join();
  ASSERT_EQ(results.size(), 3u);
  EXPECT_EQ(results[0].status().code(), 0) << results[0].status().message();
  EXPECT_EQ(results[0].frame_index(), 0);
  for (int i = 1; i < 3; ++i) {
    EXPECT_EQ(results[i].status().code(), kUnavailable) << results[i].status().message();
    EXPECT_EQ(results[i].timestamp_us(), 1'000'000 + 500'000 * i);
  }
  EXPECT_EQ(finish.code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(finish.message(), "the server is shutting down");
}

TEST_F(GrpcServiceTest, CancelledStreamKeepsTheSessionForANewStream) {
  Start();
  {
    client::SceneStream stream(client_.get(), "resumed");
    ASSERT_TRUE(stream.Send(Frame("", 0, true)));
    v1::FrameResult r;
    ASSERT_TRUE(stream.Read(&r));
    EXPECT_EQ(r.frame_index(), 0);
    stream.Cancel();
    while (stream.Read(&r)) {
    }
    EXPECT_EQ(stream.Finish().code(), absl::StatusCode::kCancelled);
  }
  absl::Status finish;
  std::vector<v1::FrameResult> results = StreamAll("resumed", {Frame("", 1)}, &finish);
  EXPECT_TRUE(finish.ok()) << finish;
  ASSERT_EQ(results.size(), 1u);
  EXPECT_EQ(results[0].frame_index(), 1);
  EXPECT_TRUE(results[0].used_history());
}

TEST_F(GrpcServiceTest, CancelDropsTheFramesNotYetRunAndANewStreamSendsThemAgain) {
  Start();
  model_->Block();
  {
    client::SceneStream stream(client_.get(), "dropped");
    for (int i = 0; i < 3; ++i) ASSERT_TRUE(stream.Send(Frame("", i, i == 0)));
    model_->WaitForCalls(1);  // frame 0 runs; 1 and 2 wait behind it
    while (client_->DescribeSession("dropped")->frames_queued() < 3) {
      absl::SleepFor(absl::Milliseconds(5));
    }
    stream.Cancel();
    v1::FrameResult r;
    while (stream.Read(&r)) {
    }
    EXPECT_EQ(stream.Finish().code(), absl::StatusCode::kCancelled);
  }
  streams_.AwaitNoStreams();  // the server has seen the cancel; the running frame may finish
  model_->Unblock();
  while (client_->DescribeSession("dropped")->frames_queued() > 0) {
    absl::SleepFor(absl::Milliseconds(5));
  }
  const v1::SessionInfo info = client_->DescribeSession("dropped").value();
  EXPECT_EQ(info.frames_processed(), 1);
  EXPECT_EQ(info.frame_index(), 0);
  EXPECT_EQ(info.last_timestamp_us(), Frame("", 0).timestamp_us());
  EXPECT_EQ(info.scene_start_timestamp_us(), Frame("", 0).timestamp_us());
  EXPECT_EQ(client_->GetLatest("dropped")->frame_index(), 0);  // the running frame's result
  EXPECT_EQ(model_->batches().size(), 1u);
  // The resume rule of the proto: resend every frame after last_timestamp_us, without a restart.
  std::vector<v1::Frame> resent;
  for (int i = 0; i < 3; ++i) {
    if (Frame("", i).timestamp_us() > info.last_timestamp_us()) resent.push_back(Frame("", i));
  }
  ASSERT_EQ(resent.size(), 2u);
  absl::Status finish;
  std::vector<v1::FrameResult> results = StreamAll("dropped", std::move(resent), &finish);
  EXPECT_TRUE(finish.ok()) << finish;
  ASSERT_EQ(results.size(), 2u);
  for (int i = 0; i < 2; ++i) {
    EXPECT_EQ(results[i].status().code(), 0) << results[i].status().message();
    EXPECT_EQ(results[i].frame_index(), i + 1);
    EXPECT_TRUE(results[i].used_history());
  }
}

// The client library keeps as many frames of a stream unanswered as the server reads by default.
TEST(GrpcServiceDefaultsTest, TheClientsStreamWindowIsTheServersInFlightLimit) {
  EXPECT_EQ(client::ClientOptions().stream_window_frames,
            server::ServiceOptions().max_frames_in_flight_per_stream);
}

// A client that sends frames and never reads its results: its window (a tiny one here) fills,
// its writes stop completing, and the stream stops reading once max_frames_in_flight_per_stream
// results are unwritten, so it gets no more worker time; a reading stream meanwhile runs on.
TEST_F(GrpcServiceTest, AStreamThatNeverReadsStopsRunningAtItsInFlightLimit) {
  Start();
  auto stub = testing::TinyWindowStub(server_->port());
  grpc::ClientContext context;
  context.AddMetadata(server::kSessionIdMetadataKey, "deaf");
  auto stream = stub->StreamScene(&context);
  constexpr int kOffered = 60;
  std::thread writer([&] {
    for (int i = 0; i < kOffered; ++i) {
      if (!stream->Write(Frame("", i, i == 0))) break;
    }
  });
  // Until the server stops running its frames (no change for 500 ms).
  int64_t ran = 0;
  while (true) {
    absl::SleepFor(absl::Milliseconds(500));
    absl::StatusOr<v1::SessionInfo> info = client_->DescribeSession("deaf");
    const int64_t now = info.ok() ? info->frames_processed() : 0;
    if (now > 0 && now == ran) break;
    ran = now;
  }
  // A reading stream is served meanwhile.
  absl::Status finish;
  std::vector<v1::Frame> frames;
  for (int i = 0; i < 5; ++i) frames.push_back(Frame("", i, i == 0));
  EXPECT_EQ(StreamAll("hearing", std::move(frames), &finish).size(), 5u);
  EXPECT_TRUE(finish.ok()) << finish;
  const int64_t in_flight = testing::LoopbackOptions(kCameras).service.max_frames_in_flight_per_stream;
  const int64_t result_bytes = client_->GetLatest("deaf")->ByteSizeLong();
  // What ran: the results the client's 1 KiB window took, the in-flight limit's, and one write.
  std::printf("a stream that never reads: %lld of %d frames ran (results of %lld bytes)\n",
              static_cast<long long>(ran), kOffered, static_cast<long long>(result_bytes));
  EXPECT_GE(ran, in_flight);
  EXPECT_LE(ran, in_flight + 1 + 1024 / result_bytes + 1);
  EXPECT_EQ(client_->DescribeSession("deaf")->frames_processed(), ran);
  context.TryCancel();
  writer.join();
}

TEST_F(GrpcServiceTest, ADetectPastItsDeadlineIsDroppedBeforeItRuns) {
  Start();
  ASSERT_TRUE(client_->Detect(Frame("unary", 0, true)).ok());
  model_->Block();
  std::thread first([&] { EXPECT_TRUE(client_->Detect(Frame("unary", 1)).ok()); });
  model_->WaitForCalls(2);  // frame 1 runs; frame 2 will wait behind it
  {
    client::ClientOptions options;
    options.target = "127.0.0.1:" + std::to_string(server_->port());
    options.retry.max_attempts = 1;
    options.call_timeout_ms = 200;
    std::unique_ptr<client::MambaBevClient> impatient = client::MambaBevClient::Create(options).value();
    EXPECT_EQ(impatient->Detect(Frame("unary", 2)).status().code(), absl::StatusCode::kDeadlineExceeded);
  }
  // Frame 2 was accepted (it waits behind frame 1 of its session), then its call expired.
  EXPECT_EQ(client_->DescribeSession("unary")->frames_queued(), 2);
  model_->Unblock();
  first.join();
  while (client_->DescribeSession("unary")->frames_queued() > 0) absl::SleepFor(absl::Milliseconds(5));
  EXPECT_EQ(client_->DescribeSession("unary")->frames_processed(), 2);
  EXPECT_EQ(model_->batches().size(), 2u);  // frame 2 never ran
  // Its timestamp was released: the same frame can be sent again.
  const absl::StatusOr<v1::FrameResult> again = client_->Detect(Frame("unary", 2));
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(again->frame_index(), 2);
}

}  // namespace
}  // namespace mambabev
