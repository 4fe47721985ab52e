#include "server/grpc/mambabev_service.h"

#include <atomic>
#include <memory>
#include <optional>
#include <utility>

#include <grpcpp/support/message_allocator.h>

#include "absl/strings/str_cat.h"
#include "base/status_macros.h"
#include "server/core/frame_validator.h"
#include "server/grpc/convert.h"
#include "server/grpc/stream_scene_reactor.h"
#include "server/grpc/watch_session_reactor.h"

namespace mambabev::server {
namespace {

std::string MetadataValue(const grpc::CallbackServerContext& context, const char* key) {
  const auto& metadata = context.client_metadata();
  auto it = metadata.find(key);
  if (it == metadata.end()) return "";
  return std::string(it->second.data(), it->second.size());
}

}  // namespace

std::string MetadataSessionIdOf(const grpc::CallbackServerContext& context) {
  return MetadataValue(context, kSessionIdMetadataKey);
}

absl::Status ValidateServiceOptions(const ServiceOptions& o) {
  if (o.max_frames_in_flight_per_stream <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_frames_in_flight_per_stream must be positive; was ", o.max_frames_in_flight_per_stream));
  }
  if (o.overload_retry_delay_ms < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "overload_retry_delay_ms must be non-negative; was ", o.overload_retry_delay_ms));
  }
  if (o.max_concurrent_streams <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_concurrent_streams must be positive; was ", o.max_concurrent_streams));
  }
  if (o.max_frame_bytes_held <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_frame_bytes_held must be positive; was ", o.max_frame_bytes_held));
  }
  if (o.max_watch_buffer <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_watch_buffer must be positive; was ", o.max_watch_buffer));
  }
  if (o.default_watch_buffer <= 0 || o.default_watch_buffer > o.max_watch_buffer) {
    return absl::InvalidArgumentError(absl::StrCat("default_watch_buffer must be in [1, ",
                                                   o.max_watch_buffer, "]; was ",
                                                   o.default_watch_buffer));
  }
  return absl::OkStatus();
}

MambaBevService::MambaBevService(const ServiceOptions& options, WatchHub* hub,
                                 TenantAuthenticator auth)
    : options_(options),
      hub_(hub),
      auth_(std::move(auth)),
      frame_bytes_(options.max_frame_bytes_held) {}

absl::Status MambaBevService::TakeFrameBytes(int64_t bytes) {
  if (!frame_bytes_.TryTake(bytes)) {
    hub_->OnRejected(RejectReason::kFrameBytesFull);
    return absl::ResourceExhaustedError(absl::StrCat(
        "the server holds ", frame_bytes_.held_bytes(), " bytes of frames not yet decoded and this "
        "frame has ", bytes, " (max_frame_bytes_held ", frame_bytes_.limit_bytes(), "); retry shortly"));
  }
  hub_->OnFrameBytesHeld(frame_bytes_.held_bytes());
  return absl::OkStatus();
}

void MambaBevService::GiveFrameBytes(int64_t bytes) {
  frame_bytes_.Give(bytes);
  hub_->OnFrameBytesHeld(frame_bytes_.held_bytes());
}

absl::StatusOr<std::string> MambaBevService::Authenticate(
    const grpc::CallbackServerContext& context) const {
  absl::StatusOr<std::string> tenant = auth_.Authenticate(context);
  if (absl::IsUnauthenticated(tenant.status())) hub_->OnUnauthenticated();
  return tenant;
}

void MambaBevService::Attach(const ServiceCore* core) { core_.store(core); }

void MambaBevService::BeginShutdown() { shutting_down_.store(true); }

void MambaBevService::EndCalls(const grpc::Status& status) {
  std::vector<StreamSceneReactor*> pinned;
  {
    absl::MutexLock lock(&mu_);
    calls_ended_ = true;
    end_status_ = status;
    for (StreamSceneReactor* reactor : streams_) {
      reactor->PinForEnd(status);
      pinned.push_back(reactor);
    }
  }
  for (StreamSceneReactor* reactor : pinned) reactor->EndUnpin();
  hub_->EndAll(status);
}

absl::Status MambaBevService::RegisterStream(StreamSceneReactor* reactor) {
  absl::MutexLock lock(&mu_);
  if (calls_ended_) return absl::UnavailableError("the server is shutting down");
  if (static_cast<int>(streams_.size()) >= options_.max_concurrent_streams) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "the server has ", streams_.size(), " open streams (max_concurrent_streams); retry "
        "shortly or on another replica"));
  }
  streams_.insert(reactor);
  hub_->OnStreamCount(static_cast<int>(streams_.size()));
  return absl::OkStatus();
}

void MambaBevService::UnregisterStream(StreamSceneReactor* reactor) {
  absl::MutexLock lock(&mu_);
  if (streams_.erase(reactor) == 0) return;
  hub_->OnStreamCount(static_cast<int>(streams_.size()));
}

bool MambaBevService::AwaitStreamsDone(absl::Time deadline) {
  absl::MutexLock lock(&mu_);
  return mu_.AwaitWithDeadline(absl::Condition(this, &MambaBevService::NoStreamsOpen), deadline);
}

bool MambaBevService::NoStreamsOpen() const { return streams_.empty(); }

int MambaBevService::open_streams() const {
  absl::MutexLock lock(&mu_);
  return static_cast<int>(streams_.size());
}

absl::StatusOr<MambaBevService::Caller> MambaBevService::BeginCall(
    const grpc::CallbackServerContext& context, const std::string* session_in_message) const {
  MAMBABEV_ASSIGN_OR_RETURN(std::string tenant, Authenticate(context));
  MAMBABEV_ASSIGN_OR_RETURN(const ServiceCore* core, ReadyCore());
  std::string session;
  if (session_in_message != nullptr) {
    MAMBABEV_ASSIGN_OR_RETURN(session, QuerySession(context, *session_in_message));
  }
  return Caller{std::move(tenant), core, std::move(session)};
}

template <typename Answer>
grpc::ServerUnaryReactor* MambaBevService::Query(grpc::CallbackServerContext* context,
                                                 const std::string* session_in_message,
                                                 Answer answer) {
  absl::StatusOr<Caller> caller = BeginCall(*context, session_in_message);
  return FinishUnary(context, caller.ok() ? answer(*caller) : caller.status());
}

absl::StatusOr<const ServiceCore*> MambaBevService::ReadyCore() const {
  const ServiceCore* core = core_.load();
  if (core == nullptr) return absl::UnavailableError("the model is loading; retry shortly");
  return core;
}

absl::Status MambaBevService::Submit(FrameRequest frame, Batcher::Callback done,
                                     Batcher::DecodedCallback decoded) {
  absl::StatusOr<const ServiceCore*> core = ReadyCore();
  if (!core.ok()) return core.status();
  absl::Status submitted =
      shutting_down_.load()
          ? absl::UnavailableError("the server is shutting down")
          : (*core)->batcher->Submit(std::move(frame), std::move(done), std::move(decoded));
  if (absl::IsUnavailable(submitted) && shutting_down_.load()) refused_in_shutdown_.fetch_add(1);
  return submitted;
}

void MambaBevService::FinishWith(grpc::CallbackServerContext* context,
                                 grpc::ServerUnaryReactor* reactor, const absl::Status& status) {
  if (absl::IsResourceExhausted(status)) {
    context->AddTrailingMetadata(kRetryDelayMetadataKey,
                                 absl::StrCat(options_.overload_retry_delay_ms));
  }
  reactor->Finish(ToGrpcStatus(status));
}

grpc::ServerUnaryReactor* MambaBevService::FinishUnary(grpc::CallbackServerContext* context,
                                                      const absl::Status& status) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  FinishWith(context, reactor, status);
  return reactor;
}

absl::StatusOr<std::string> MambaBevService::QuerySession(
    const grpc::CallbackServerContext& context, const std::string& in_message) const {
  absl::StatusOr<std::string> session = ResolveSessionId(in_message, MetadataSessionIdOf(context));
  if (!session.ok()) return session.status();
  absl::Status valid = ValidateSessionId(*session);
  if (!valid.ok()) return valid;
  return session;
}

namespace {

// A unary Detect call: once the call is cancelled (by the client, its deadline or a dropped
// connection) its frame, if not yet running, is answered CANCELLED without running, exactly as a
// cancelled stream's frames are. Owned by gRPC: deletes itself in OnDone, which gRPC calls only
// after Finish, so the frame's completion callback may use it until then.
class DetectReactor : public grpc::ServerUnaryReactor {
 public:
  std::shared_ptr<const std::atomic<bool>> cancelled() const { return cancelled_; }
  void OnCancel() override { cancelled_->store(true); }
  void OnDone() override { delete this; }

 private:
  std::shared_ptr<std::atomic<bool>> cancelled_ = std::make_shared<std::atomic<bool>>(false);
};

// The frame of a unary Detect call, taken from the call's message holder, which hands out the
// request mutable (gRPC reads it no more once the handler runs; the holder lives until the call
// ends): its image bytes move into the FrameRequest instead of being copied, and the request
// holds none of them for the rest of the call. A copy only where gRPC provides no holder.
v1::Frame TakeDetectFrame(grpc::CallbackServerContext* context, const v1::Frame* frame) {
  auto* messages = static_cast<grpc::MessageHolder<v1::Frame, v1::FrameResult>*>(
      context->GetRpcAllocatorState());
  if (messages == nullptr || messages->request() != frame) return *frame;
  return std::move(*messages->request());
}

}  // namespace

grpc::ServerBidiReactor<v1::Frame, v1::FrameResult>* MambaBevService::StreamScene(
    grpc::CallbackServerContext* context) {
  return new StreamSceneReactor(this, context);
}

grpc::ServerUnaryReactor* MambaBevService::Detect(grpc::CallbackServerContext* context,
                                                  const v1::Frame* frame,
                                                  v1::FrameResult* result) {
  absl::StatusOr<std::string> tenant = Authenticate(*context);
  if (!tenant.ok()) return FinishUnary(context, tenant.status());
  absl::StatusOr<FrameRequest> request =
      FrameFromProto(TakeDetectFrame(context, frame), *tenant, MetadataSessionIdOf(*context));
  if (!request.ok()) {
    hub_->OnRejected(RejectReason::kInvalidFrame);
    return FinishUnary(context, request.status());
  }
  const int64_t bytes = EncodedBytes(*request);
  absl::Status taken = TakeFrameBytes(bytes);
  if (!taken.ok()) return FinishUnary(context, taken);
  auto* reactor = new DetectReactor();
  request->cancelled = reactor->cancelled();
  auto done = [this, context, reactor, result](absl::StatusOr<FrameResult> outcome) {
    if (outcome.ok()) ResultToProto(*outcome, result);
    FinishWith(context, reactor, outcome.status());
  };
  auto decoded = [this, bytes] { GiveFrameBytes(bytes); };
  absl::Status submitted = Submit(*std::move(request), std::move(done), std::move(decoded));
  if (!submitted.ok()) {
    GiveFrameBytes(bytes);
    FinishWith(context, reactor, submitted);
  }
  return reactor;
}

grpc::ServerUnaryReactor* MambaBevService::GetLatest(grpc::CallbackServerContext* context,
                                                     const v1::GetLatestRequest* request,
                                                     v1::FrameResult* result) {
  return Query(context, &request->session_id(), [result](const Caller& caller) {
    MAMBABEV_ASSIGN_OR_RETURN(const std::shared_ptr<const FrameResult> latest,
                              caller.core->sessions->GetLatest(caller.tenant, caller.session));
    ResultToProto(*latest, result);
    return absl::OkStatus();
  });
}

grpc::ServerWriteReactor<v1::WatchEvent>* MambaBevService::WatchSession(
    grpc::CallbackServerContext* context, const v1::WatchRequest* request) {
  absl::StatusOr<Caller> caller = BeginCall(*context, &request->session_id());
  const int buffer = request->buffer_size() == 0 ? options_.default_watch_buffer
                                                 : request->buffer_size();
  SessionKey key;
  std::optional<grpc::Status> error;
  if (!caller.ok()) {
    error = ToGrpcStatus(caller.status());
  } else if (buffer < 0 || buffer > options_.max_watch_buffer) {
    error = grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                         absl::StrCat("buffer_size: must be in [0, ", options_.max_watch_buffer,
                                      "] (0: ", options_.default_watch_buffer, "); was ",
                                      request->buffer_size()));
  } else {
    key = SessionKey(caller->tenant, caller->session);
    absl::StatusOr<SessionInfo> info = caller->core->sessions->Describe(key.first, key.second);
    if (!info.ok()) error = ToGrpcStatus(info.status());
  }
  return new WatchSessionReactor(hub_, key, error.has_value() ? 1 : buffer, error);
}

grpc::ServerUnaryReactor* MambaBevService::EndSession(grpc::CallbackServerContext* context,
                                                      const v1::EndSessionRequest* request,
                                                      v1::EndSessionResponse* response) {
  return Query(context, &request->session_id(), [this, response](const Caller& caller) {
    const SessionKey key(caller.tenant, caller.session);
    MAMBABEV_ASSIGN_OR_RETURN(const SessionInfo info,
                              caller.core->sessions->Describe(key.first, key.second));
    MAMBABEV_RETURN_IF_ERROR(caller.core->sessions->End(key.first, key.second));
    hub_->EndSession(key, grpc::Status::OK);
    *response->mutable_session() = SessionInfoToProto(info);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MambaBevService::DescribeSession(
    grpc::CallbackServerContext* context, const v1::DescribeSessionRequest* request,
    v1::SessionInfo* response) {
  return Query(context, &request->session_id(), [response](const Caller& caller) {
    MAMBABEV_ASSIGN_OR_RETURN(const SessionInfo info,
                              caller.core->sessions->Describe(caller.tenant, caller.session));
    *response = SessionInfoToProto(info);
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MambaBevService::ListSessions(grpc::CallbackServerContext* context,
                                                        const v1::ListSessionsRequest* request,
                                                        v1::ListSessionsResponse* response) {
  return Query(context, nullptr, [response](const Caller& caller) {
    for (const SessionInfo& info : caller.core->sessions->List(caller.tenant)) {
      *response->add_sessions() = SessionInfoToProto(info);
    }
    return absl::OkStatus();
  });
}

grpc::ServerUnaryReactor* MambaBevService::GetModelInfo(grpc::CallbackServerContext* context,
                                                        const v1::GetModelInfoRequest* request,
                                                        v1::ModelInfo* response) {
  return Query(context, nullptr, [response](const Caller& caller) {
    *response = caller.core->model_info;
    response->set_tenant_session_capacity(caller.core->sessions->TenantCapacity(caller.tenant));
    return absl::OkStatus();
  });
}

}  // namespace mambabev::server
