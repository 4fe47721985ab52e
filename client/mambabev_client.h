// C++ client of the MambaBEV service (proto/mambabev/v1/mambabev.proto): a channel, unary calls
// with retries, and scene streams (scene_stream.h).
//
// Metadata: every call that names a session sends it as `x-session-id`, so a load balancer
// hashing on that header keeps a session on one replica (ListSessions and GetModelInfo name none).
// Every call carries `authorization: Bearer <token>` when a token is set, and
// `x-mambabev-tenant` when a tenant is set (for servers without tokens).
//
// Retries (unary calls): UNAVAILABLE, and RESOURCE_EXHAUSTED that carries the server's
// `retry-delay-ms` trailing metadata, are retried up to RetryPolicy::max_attempts in all, waiting
// between attempts (RetryBackoffMs)
//   max(initial_backoff_ms * multiplier^(attempt-1), capped at max_backoff_ms, the server's
//       `retry-delay-ms` hint), times a random factor in [1 - jitter, 1 + jitter].
// Both mean the server changed nothing (or the frame will be refused as already seen:
// OUT_OF_RANGE), so resending a frame is safe. Every other code is returned at once.
//
// RESOURCE_EXHAUSTED comes in two kinds, told apart by that trailing metadata:
// - with `retry-delay-ms`: the server is overloaded (queue, sessions, frame rate, or, for a
//   StreamScene call, its stream limit --max_concurrent_streams). Retryable after the hint.
// - without it: gRPC itself ended the call because a message was larger than a size limit: a
//   frame over the server's --max_message_bytes (the server never sees it), or a message over
//   this client's ClientOptions::max_message_bytes. The same frame will never fit: it is not
//   retried, and the error (MessageTooLargeError) says so. The same holds for a StreamScene call
//   (SceneStream::Finish, scene_stream.h); in a stream this ends the whole call, not one frame.
//
// "Session unknown" policy: a Detect answered FAILED_PRECONDITION means the server does not know
// the session (it was evicted, or this client was moved to another replica). The client does not
// resend that frame; DetectSession (and SceneStream) mark the session so that the NEXT frame goes
// out with start_of_scene = true, which restarts the scene on the serving replica (the first
// frame after the restart runs without history).
//
// Threading: a MambaBevClient may be used from many threads at once.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include <grpcpp/channel.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "mambabev/v1/mambabev.grpc.pb.h"

namespace mambabev::client {

struct RetryPolicy {
  // Attempts in all, the first included; 1 disables retries. Must be positive.
  int max_attempts = 4;
  // Wait before the second attempt, and the growth per attempt. initial must be non-negative,
  // multiplier >= 1.
  int64_t initial_backoff_ms = 50;
  double multiplier = 2.0;
  // Cap on the exponential part (the server's hint may exceed it). Must be >= initial.
  int64_t max_backoff_ms = 2000;
  // Relative random spread of each wait, in [0, 1).
  double jitter = 0.2;
};

struct ClientOptions {
  // host:port (or any gRPC target URI). Required.
  std::string target;
  // TLS: the CA bundle (PEM file) that signed the server's certificate. Empty: plaintext, unless
  // `tls` is set (then the system's roots).
  bool tls = false;
  std::string tls_ca_file;
  // Mutual TLS: this client's certificate chain and key (PEM files), both or neither.
  std::string tls_cert_file;
  std::string tls_key_file;
  // Sent as `authorization: Bearer <token>` on every call; empty: none.
  std::string bearer_token;
  // Sent as `x-mambabev-tenant` on every call; empty: none.
  std::string tenant;
  // Deadline of each unary attempt and of a whole scene stream, ms. Must be positive.
  int64_t call_timeout_ms = 30'000;
  int64_t stream_timeout_ms = 3'600'000;
  // Largest message the client accepts / sends, bytes. Must be positive.
  int max_message_bytes = 64 << 20;
  // Frames a SceneStream keeps sent and unanswered (scene_stream.h): Send waits for a result
  // before sending more. The default is the server's --max_frames_in_flight_per_stream default;
  // a server reads no more of a stream than its own limit, so frames beyond it would only wait
  // in transport buffers. Must be positive.
  int stream_window_frames = 4;
  RetryPolicy retry;
  // SceneSender (scene_sender.h): StreamScene calls in a row without an OK result before a scene
  // gives up, and the waits between them. Longer than `retry`: a proxy takes a dead replica out
  // of its ring only after its health checks fail (deploy/haproxy: about 2 s).
  RetryPolicy stream_retry = {/*max_attempts=*/8, /*initial_backoff_ms=*/100, /*multiplier=*/2.0,
                              /*max_backoff_ms=*/2000, /*jitter=*/0.2};
  // SceneSender: how long the channel may take to connect before a stream call, ms; past it the
  // attempt fails UNAVAILABLE (and is retried under stream_retry). Must be positive.
  int64_t connect_timeout_ms = 5'000;
};

// grpc::Status -> absl::Status with the same code and message.
absl::Status FromGrpcStatus(const grpc::Status& status);

// The server's `retry-delay-ms` hint in a finished call's trailing metadata (ms, >= 0), or
// nullopt when the call carries none (or an unreadable one).
std::optional<int64_t> RetryDelayHintMs(const grpc::ClientContext& context);

// The error for a RESOURCE_EXHAUSTED without a retry hint (see the file comment): the same code,
// and a message naming the size limits (the server's --max_message_bytes, this client's
// `client_max_message_bytes`), saying that it is not retried, and ending with gRPC's own message.
absl::Status MessageTooLargeError(const grpc::Status& status, int client_max_message_bytes);

// The wait before attempt `failed_attempts` + 1, ms (the formula of the file comment, jittered).
int64_t RetryBackoffMs(const RetryPolicy& policy, int failed_attempts, int64_t server_hint_ms);

// Adds the metadata described in the file comment to a call's context (`session_id` may be "").
void AddCallMetadata(const ClientOptions& options, const std::string& session_id,
                     grpc::ClientContext* context);

class MambaBevClient {
 public:
  // INVALID_ARGUMENT naming the first invalid option, NOT_FOUND for an unreadable TLS file.
  // Does not connect yet.
  static absl::StatusOr<std::unique_ptr<MambaBevClient>> Create(const ClientOptions& options);

  // One frame (retried as described above). The frame's session_id must be set.
  absl::StatusOr<v1::FrameResult> Detect(const v1::Frame& frame);
  absl::StatusOr<v1::FrameResult> GetLatest(const std::string& session_id);
  absl::StatusOr<v1::SessionInfo> EndSession(const std::string& session_id);
  absl::StatusOr<v1::SessionInfo> DescribeSession(const std::string& session_id);
  absl::StatusOr<v1::ListSessionsResponse> ListSessions();
  absl::StatusOr<v1::ModelInfo> GetModelInfo();

  // grpc.health.v1.Health/Check of `service` ("" is the whole server): true for SERVING, false
  // for NOT_SERVING (and the other non-serving states). Not retried.
  absl::StatusOr<bool> CheckHealth(const std::string& service = "");

  // Waits until the channel is connected, up to `timeout_ms`. UNAVAILABLE on timeout.
  absl::Status WaitForConnected(int64_t timeout_ms);

  v1::MambaBEV::Stub* stub() { return stub_.get(); }
  const std::shared_ptr<grpc::Channel>& channel() const { return channel_; }
  const ClientOptions& options() const { return options_; }

 private:
  MambaBevClient(const ClientOptions& options, std::shared_ptr<grpc::Channel> channel);

  const ClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::MambaBEV::Stub> stub_;
};

// Feeds one scene frame by frame through Detect, applying the "session unknown" policy: after a
// FAILED_PRECONDITION answer, the next frame is sent with start_of_scene = true.
// Threading: one thread at a time.
class DetectSession {
 public:
  // `client` must outlive this object.
  DetectSession(MambaBevClient* client, std::string session_id)
      : client_(client), session_id_(std::move(session_id)) {}

  // Sets the frame's session_id (and start_of_scene when a restart is pending) and sends it.
  absl::StatusOr<v1::FrameResult> Detect(v1::Frame frame);
  // Whether the next frame will restart the scene.
  bool restart_pending() const { return restart_pending_; }

 private:
  MambaBevClient* client_;
  std::string session_id_;
  bool restart_pending_ = false;
};

}  // namespace mambabev::client
