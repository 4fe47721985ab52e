// The gRPC service mambabev.v1.MambaBEV on the callback API, over the server core.
//
// Every RPC authenticates the caller and resolves its tenant (tenant_auth.h; UNAUTHENTICATED
// first, before any other check) and the session (the request's session_id or x-session-id
// metadata); a tenant sees only its own sessions (another tenant's id is NOT_FOUND), and maps the core's absl::Status to a
// grpc::Status with the same code and message (convert.h). RESOURCE_EXHAUSTED carries the
// `retry-delay-ms` hint (trailing metadata, or Status.retry_delay_ms inside a stream).
//
// Lifecycle: the service serves before the model is loaded (every call but health answers
// UNAVAILABLE "the model is loading") until Attach(); BeginShutdown() refuses new frames with
// UNAVAILABLE; EndCalls() ends the open streams (after their pending results) and watchers with
// UNAVAILABLE.
//
// Threading: handlers run on gRPC's threads and never block (a frame is handed to
// Batcher::Submit and answered from its callback); Attach, BeginShutdown and EndCalls may be
// called from any thread.
#pragma once

#include <atomic>
#include <cstdint>
#include <set>
#include <string>

#include <grpcpp/server_context.h>
#include <grpcpp/support/server_callback.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "mambabev/v1/mambabev.grpc.pb.h"
#include "server/core/batcher.h"
#include "server/core/session_store.h"
#include "server/grpc/frame_byte_budget.h"
#include "server/grpc/tenant_auth.h"
#include "server/grpc/watch_hub.h"

namespace mambabev::server {

class StreamSceneReactor;

struct ServiceOptions {
  // Frames of one StreamScene call read and not yet answered (submitted, or answered and waiting
  // to be written). At the limit the reactor stops reading, so gRPC flow control slows the
  // client instead of frames being refused. Keep it <= the batcher's
  // max_queued_frames_per_session so one stream alone never meets RESOURCE_EXHAUSTED.
  // Must be positive.
  int max_frames_in_flight_per_stream = 4;
  // The retry hint sent with RESOURCE_EXHAUSTED (ms). Must be non-negative.
  int64_t overload_retry_delay_ms = 100;
  // WatchSession buffer when the request asks for 0, and the most a request may ask for.
  int default_watch_buffer = 16;
  int max_watch_buffer = 1024;
  // Open StreamScene calls; one more is refused RESOURCE_EXHAUSTED. Must be positive.
  int max_concurrent_streams = 256;
  // Encoded image bytes of the frames the service holds, read and not yet decoded, over all
  // streams and Detect calls (frame_byte_budget.h); a frame that would pass it is refused
  // RESOURCE_EXHAUSTED with the retry hint. Part of the memory bound (docs/operations.md).
  // Must be positive.
  int64_t max_frame_bytes_held = int64_t{1} << 30;
};

// What the service runs on once the model is loaded; owned by the caller, outliving the service's
// calls.
struct ServiceCore {
  Batcher* batcher = nullptr;
  SessionStore* sessions = nullptr;
  v1::ModelInfo model_info;
};

// INVALID_ARGUMENT naming the first invalid option.
absl::Status ValidateServiceOptions(const ServiceOptions& options);

class MambaBevService final : public v1::MambaBEV::CallbackService {
 public:
  // `options` must be valid; `hub` (also the service's observer) must outlive the service.
  MambaBevService(const ServiceOptions& options, WatchHub* hub, TenantAuthenticator auth);

  // Starts serving `core` (once). Until then calls answer UNAVAILABLE.
  void Attach(const ServiceCore* core);
  // New frames are refused with UNAVAILABLE from now on.
  void BeginShutdown();
  // Frames refused UNAVAILABLE since BeginShutdown (by the service, or by the draining batcher).
  int64_t frames_refused_in_shutdown() const { return refused_in_shutdown_.load(); }
  // Open StreamScene calls.
  int open_streams() const;
  // Open streams finish with `status` after writing their pending results; watchers too; streams
  // started later end at once.
  void EndCalls(const grpc::Status& status);

  grpc::ServerBidiReactor<v1::Frame, v1::FrameResult>* StreamScene(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* Detect(grpc::CallbackServerContext* context, const v1::Frame* frame,
                                   v1::FrameResult* result) override;
  grpc::ServerUnaryReactor* GetLatest(grpc::CallbackServerContext* context,
                                      const v1::GetLatestRequest* request,
                                      v1::FrameResult* result) override;
  grpc::ServerWriteReactor<v1::WatchEvent>* WatchSession(
      grpc::CallbackServerContext* context, const v1::WatchRequest* request) override;
  grpc::ServerUnaryReactor* EndSession(grpc::CallbackServerContext* context,
                                       const v1::EndSessionRequest* request,
                                       v1::EndSessionResponse* response) override;
  grpc::ServerUnaryReactor* DescribeSession(grpc::CallbackServerContext* context,
                                            const v1::DescribeSessionRequest* request,
                                            v1::SessionInfo* response) override;
  grpc::ServerUnaryReactor* ListSessions(grpc::CallbackServerContext* context,
                                         const v1::ListSessionsRequest* request,
                                         v1::ListSessionsResponse* response) override;
  grpc::ServerUnaryReactor* GetModelInfo(grpc::CallbackServerContext* context,
                                         const v1::GetModelInfoRequest* request,
                                         v1::ModelInfo* response) override;

  // ---- For the stream reactors -------------------------------------------------------------
  // Batcher::Submit, or UNAVAILABLE while loading or shutting down (then `done` is never called).
  absl::Status Submit(FrameRequest frame, Batcher::Callback done,
                      Batcher::DecodedCallback decoded = nullptr);
  // The caller's tenant (tenant_auth.h), counting refusals.
  absl::StatusOr<std::string> Authenticate(const grpc::CallbackServerContext& context) const;
  // UNAVAILABLE once EndCalls has run, RESOURCE_EXHAUSTED at max_concurrent_streams: then the
  // reactor is not registered and ends itself with that status.
  absl::Status RegisterStream(StreamSceneReactor* reactor);
  void UnregisterStream(StreamSceneReactor* reactor);
  // Blocks until every registered stream is done (OnDone) or `deadline`; whether all were.
  bool AwaitStreamsDone(absl::Time deadline);
  // Takes `bytes` (EncodedBytes of a frame just read) from the frame budget: RESOURCE_EXHAUSTED
  // naming the limit when it is spent. Give them back with GiveFrameBytes once the frame's
  // images are decoded or the frame is refused.
  absl::Status TakeFrameBytes(int64_t bytes);
  void GiveFrameBytes(int64_t bytes);
  const ServiceOptions& options() const { return options_; }
  ServerObserver* observer() const { return hub_; }

 private:
  bool NoStreamsOpen() const ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // Who calls, on what: the start of every query (the unary ones and WatchSession).
  struct Caller {
    std::string tenant;
    const ServiceCore* core;
    std::string session;  // the session the call names; "" for a call about no one session
  };
  // Authenticate, then ReadyCore, then, for a call about one session (`session_in_message`: the
  // request's session_id field), QuerySession: UNAUTHENTICATED first, then UNAVAILABLE while
  // loading, then INVALID_ARGUMENT for the session id. `session_in_message` may be null.
  absl::StatusOr<Caller> BeginCall(const grpc::CallbackServerContext& context,
                                   const std::string* session_in_message) const;
  // A unary query whole: BeginCall, then `answer(caller)` (an absl::Status, filling the response
  // when OK); finishes the call on the context's default reactor, which it returns, with the
  // first error or with answer's status. Runs on the handler's thread; `answer` must not block.
  template <typename Answer>
  grpc::ServerUnaryReactor* Query(grpc::CallbackServerContext* context,
                                  const std::string* session_in_message, Answer answer);
  // The attached core, or UNAVAILABLE.
  absl::StatusOr<const ServiceCore*> ReadyCore() const;
  // Finishes a unary call with `status`, adding the retry hint for RESOURCE_EXHAUSTED.
  void FinishWith(grpc::CallbackServerContext* context, grpc::ServerUnaryReactor* reactor,
                  const absl::Status& status);
  // The same on the context's default reactor, which it returns.
  grpc::ServerUnaryReactor* FinishUnary(grpc::CallbackServerContext* context,
                                        const absl::Status& status);
  // The session a query names (request field or metadata), checked by ValidateSessionId.
  absl::StatusOr<std::string> QuerySession(const grpc::CallbackServerContext& context,
                                           const std::string& in_message) const;

  const ServiceOptions options_;
  WatchHub* const hub_;
  const TenantAuthenticator auth_;
  std::atomic<const ServiceCore*> core_{nullptr};
  std::atomic<bool> shutting_down_{false};
  std::atomic<int64_t> refused_in_shutdown_{0};
  FrameByteBudget frame_bytes_;
  mutable absl::Mutex mu_;
  std::set<StreamSceneReactor*> streams_ ABSL_GUARDED_BY(mu_);
  bool calls_ended_ ABSL_GUARDED_BY(mu_) = false;
  grpc::Status end_status_ ABSL_GUARDED_BY(mu_);
};

// The x-session-id metadata ("" when absent).
std::string MetadataSessionIdOf(const grpc::CallbackServerContext& context);

}  // namespace mambabev::server
