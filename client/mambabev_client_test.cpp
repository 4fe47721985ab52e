#include "client/mambabev_client.h"

#include <gtest/gtest.h>

#include <deque>
#include <memory>
#include <string>
#include <vector>

#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server.h>
#include <grpcpp/server_builder.h>

#include "absl/synchronization/mutex.h"

namespace mambabev::client {
namespace {

// Answers Detect with the scripted statuses in turn (then OK), recording what each call carried.
// RESOURCE_EXHAUSTED carries the `retry-delay-ms` hint unless SendHint(false).
class ScriptedService final : public v1::MambaBEV::CallbackService {
 public:
  void Script(std::vector<grpc::Status> statuses) {
    absl::MutexLock lock(&mu_);
    script_.assign(statuses.begin(), statuses.end());
  }
  void SendHint(bool hint) {
    absl::MutexLock lock(&mu_);
    hint_ = hint;
  }
  struct Call {
    std::string metadata_session;
    bool start_of_scene = false;
  };
  std::vector<Call> calls() {
    absl::MutexLock lock(&mu_);
    return calls_;
  }

  grpc::ServerUnaryReactor* Detect(grpc::CallbackServerContext* context, const v1::Frame* frame,
                                   v1::FrameResult* result) override {
    grpc::Status status = grpc::Status::OK;
    bool hint = true;
    {
      absl::MutexLock lock(&mu_);
      auto it = context->client_metadata().find("x-session-id");
      calls_.push_back({it == context->client_metadata().end()
                            ? ""
                            : std::string(it->second.data(), it->second.size()),
                        frame->start_of_scene()});
      if (!script_.empty()) {
        status = script_.front();
        script_.pop_front();
      }
      hint = hint_;
    }
    if (status.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED && hint) {
      context->AddTrailingMetadata("retry-delay-ms", "3");
    }
    result->set_session_id(frame->session_id());
    grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
    reactor->Finish(status);
    return reactor;
  }

 private:
  absl::Mutex mu_;
  std::deque<grpc::Status> script_ ABSL_GUARDED_BY(mu_);
  std::vector<Call> calls_ ABSL_GUARDED_BY(mu_);
  bool hint_ ABSL_GUARDED_BY(mu_) = true;
};

class MambaBevClientTest : public ::testing::Test {
 protected:
  void SetUp() override {
    grpc::ServerBuilder builder;
    int port = 0;
    builder.AddListeningPort("127.0.0.1:0", grpc::InsecureServerCredentials(), &port);
    builder.RegisterService(&service_);
    server_ = builder.BuildAndStart();
    ASSERT_NE(port, 0);
    ClientOptions options;
    options.target = "127.0.0.1:" + std::to_string(port);
    options.retry.max_attempts = 3;
    options.retry.initial_backoff_ms = 1;
    options.retry.max_backoff_ms = 4;
    client_ = MambaBevClient::Create(options).value();
  }
  void TearDown() override { server_->Shutdown(); }

  v1::Frame Frame(const std::string& session) {
    v1::Frame frame;
    frame.set_session_id(session);
    return frame;
  }

  ScriptedService service_;
  std::unique_ptr<grpc::Server> server_;
  std::unique_ptr<MambaBevClient> client_;
};

const grpc::Status kFull(grpc::StatusCode::RESOURCE_EXHAUSTED, "queue full");
const grpc::Status kDown(grpc::StatusCode::UNAVAILABLE, "shutting down");

TEST_F(MambaBevClientTest, RetriesOverloadAndUnavailableThenSucceeds) {
  service_.Script({kFull, kDown});
  absl::StatusOr<v1::FrameResult> result = client_->Detect(Frame("scene-7"));
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->session_id(), "scene-7");
  const std::vector<ScriptedService::Call> calls = service_.calls();
  ASSERT_EQ(calls.size(), 3u);
  for (const auto& call : calls) EXPECT_EQ(call.metadata_session, "scene-7");
}

TEST_F(MambaBevClientTest, GivesUpAfterMaxAttemptsWithTheLastStatus) {
  service_.Script({kFull, kFull, kFull, kFull});
  absl::StatusOr<v1::FrameResult> result = client_->Detect(Frame("s"));
  EXPECT_EQ(result.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(result.status().message(), "queue full");
  EXPECT_EQ(service_.calls().size(), 3u);
}

// RESOURCE_EXHAUSTED without the server's hint is gRPC's "message larger than max": not retried,
// and the error names the size limit.
TEST_F(MambaBevClientTest, DoesNotRetryResourceExhaustedWithoutTheRetryHint) {
  service_.SendHint(false);
  service_.Script({grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                                "Received message larger than max (9000 vs. 4096)")});
  absl::StatusOr<v1::FrameResult> result = client_->Detect(Frame("s"));
  EXPECT_EQ(result.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(result.status().message().find("--max_message_bytes"), std::string::npos)
      << result.status();
  EXPECT_NE(result.status().message().find("not retried"), std::string::npos) << result.status();
  EXPECT_NE(result.status().message().find("Received message larger than max (9000 vs. 4096)"),
            std::string::npos)
      << result.status();
  EXPECT_EQ(service_.calls().size(), 1u);
}

TEST_F(MambaBevClientTest, DoesNotRetryOtherCodes) {
  service_.Script({grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "cameras[0].data: bad")});
  absl::StatusOr<v1::FrameResult> result = client_->Detect(Frame("s"));
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(result.status().message(), "cameras[0].data: bad");
  EXPECT_EQ(service_.calls().size(), 1u);
}

TEST_F(MambaBevClientTest, DetectSessionRestartsTheSceneAfterSessionUnknown) {
  DetectSession session(client_.get(), "rebalanced");
  service_.Script({grpc::Status(grpc::StatusCode::FAILED_PRECONDITION, "restart the scene")});
  EXPECT_EQ(session.Detect(v1::Frame()).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(session.restart_pending());
  ASSERT_TRUE(session.Detect(v1::Frame()).ok());
  EXPECT_FALSE(session.restart_pending());
  ASSERT_TRUE(session.Detect(v1::Frame()).ok());
  const std::vector<ScriptedService::Call> calls = service_.calls();
  ASSERT_EQ(calls.size(), 3u);
  EXPECT_FALSE(calls[0].start_of_scene);
  EXPECT_TRUE(calls[1].start_of_scene);
  EXPECT_FALSE(calls[2].start_of_scene);
  EXPECT_EQ(calls[1].metadata_session, "rebalanced");
}

TEST(MambaBevClientOptionsTest, CreateNamesTheInvalidOption) {
  ClientOptions options;
  EXPECT_EQ(MambaBevClient::Create(options).status().message(), "target must be set (host:port)");
  options.target = "127.0.0.1:1";
  options.retry.max_attempts = 0;
  EXPECT_EQ(MambaBevClient::Create(options).status().message(),
            "retry.max_attempts must be positive; was 0");
  options.retry.max_attempts = 2;
  options.retry.jitter = 1.0;
  EXPECT_EQ(MambaBevClient::Create(options).status().message(),
            "retry.jitter must be in [0, 1); was 1");
}

}  // namespace
}  // namespace mambabev::client
