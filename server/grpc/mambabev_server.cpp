#include "server/grpc/mambabev_server.h"

#include <algorithm>
#include <utility>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server_builder.h>

#include "absl/strings/str_cat.h"
#include "server/core/model_info.h"
#include "server/core/preprocessor.h"
#include "server/grpc/convert.h"

namespace mambabev::server {
namespace {

absl::Status ValidateServerOptions(const ServerOptions& o) {
  if (o.max_receive_message_bytes <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_receive_message_bytes must be positive; was ", o.max_receive_message_bytes));
  }
  if (o.result_flush_ms <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("result_flush_ms must be positive; was ", o.result_flush_ms));
  }
  if (o.housekeeping_interval_ms <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "housekeeping_interval_ms must be positive; was ", o.housekeeping_interval_ms));
  }
  return ValidateServiceOptions(o.service);
}

}  // namespace

absl::StatusOr<std::unique_ptr<MambaBevServer>> MambaBevServer::Start(
    const ServerOptions& options, ServerObserver* observer, Clock* clock) {
  absl::Status valid = ValidateServerOptions(options);
  if (!valid.ok()) return valid;
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials =
      ServerCredentialsFor(options.tls);
  if (!credentials.ok()) return credentials.status();
  absl::StatusOr<TenantAuthenticator> auth = TenantAuthenticator();
  if (!options.auth_tokens_file.empty()) {
    auth = TenantAuthenticator::FromTokensFile(options.auth_tokens_file);
    if (!auth.ok()) return auth.status();
  }
  std::unique_ptr<MambaBevServer> server(
      new MambaBevServer(options, observer, clock, *std::move(auth)));
  grpc::EnableDefaultHealthCheckService(true);
  if (options.reflection) grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.listen_address, *credentials, &server->port_);
  builder.SetMaxReceiveMessageSize(options.max_receive_message_bytes);
  builder.RegisterService(&server->service_);
  server->server_ = builder.BuildAndStart();
  if (server->server_ == nullptr || server->port_ == 0) {
    return absl::UnavailableError(absl::StrCat("could not listen on ", options.listen_address));
  }
  server->SetServing(false);
  server->housekeeping_ = std::thread([s = server.get()] { s->Housekeeping(); });
  return server;
}

MambaBevServer::MambaBevServer(const ServerOptions& options, ServerObserver* observer,
                               Clock* clock, TenantAuthenticator auth)
    : options_(options),
      clock_(clock),
      hub_(observer),
      service_(options.service, &hub_, std::move(auth)) {}

MambaBevServer::~MambaBevServer() {
  Shutdown(absl::Now());
  if (housekeeping_.joinable()) {
    stop_housekeeping_.Notify();
    housekeeping_.join();
  }
}

absl::Status MambaBevServer::AttachModel(std::unique_ptr<InferenceModel> model,
                                         const ModelConfig& config,
                                         const std::string& weights_identity) {
  absl::MutexLock lock(&mu_);
  if (attached_ || shut_down_) {
    return absl::FailedPreconditionError("AttachModel: a model is attached or the server stopped");
  }
  FrameValidatorOptions validator_options = options_.validator;
  validator_options.max_detections = static_cast<int>(config.max_detections);
  validator_options.has_motion_head = config.motion_head;
  validator_options.has_planning_head = config.planning_head;
  if (static_cast<int64_t>(validator_options.camera_names.size()) != config.num_cameras) {
    return absl::InvalidArgumentError(absl::StrCat(
        "validator.camera_names must name the model's ", config.num_cameras, " cameras; has ",
        validator_options.camera_names.size()));
  }
  absl::StatusOr<FrameValidator> validator = FrameValidator::Create(validator_options);
  if (!validator.ok()) return validator.status();
  absl::StatusOr<Preprocessor> preprocessor =
      Preprocessor::Create(PreprocessorOptions::FromModelConfig(config));
  if (!preprocessor.ok()) return preprocessor.status();
  SessionStoreOptions session_options = options_.sessions;
  session_options.bev_elements = config.bev_h * config.bev_w * config.embed_dims;
  absl::StatusOr<std::unique_ptr<SessionStore>> sessions =
      SessionStore::Create(session_options, clock_, &hub_);
  if (!sessions.ok()) return sessions.status();
  absl::StatusOr<std::unique_ptr<Batcher>> batcher =
      Batcher::Create(options_.batcher, *std::move(validator), *std::move(preprocessor),
                      std::move(model), sessions->get(), &hub_, clock_);
  if (!batcher.ok()) return batcher.status();
  sessions_ = *std::move(sessions);
  batcher_ = *std::move(batcher);
  core_.batcher = batcher_.get();
  core_.sessions = sessions_.get();
  core_.model_info = ModelInfoToProto(
      MakeModelInfo(config, validator_options.camera_names, weights_identity),
      options_.batcher.max_batch_size);
  core_.model_info.set_state_bytes_per_session(session_options.state_bytes_per_session());
  service_.Attach(&core_);
  attached_ = true;
  SetServing(true);
  return absl::OkStatus();
}

const v1::ModelInfo* MambaBevServer::model_info() const {
  return core_.batcher == nullptr ? nullptr : &core_.model_info;
}

void MambaBevServer::SetServing(bool serving) {
  grpc::HealthCheckServiceInterface* health = server_->GetHealthCheckService();
  if (health == nullptr) return;
  health->SetServingStatus("", serving);
  health->SetServingStatus(v1::MambaBEV::service_full_name(), serving);
  hub_.OnServing(serving);
}

void MambaBevServer::Housekeeping() {
  bool broken = false;
  while (!stop_housekeeping_.WaitForNotificationWithTimeout(
      absl::Milliseconds(options_.housekeeping_interval_ms))) {
    {
      absl::MutexLock lock(&mu_);
      if (!attached_ || shut_down_) continue;
    }
    if (!broken && !batcher_->status().ok()) {
      broken = true;
      SetServing(false);
    }
    for (const SessionKey& key : hub_.WatchedSessions()) {
      if (absl::IsNotFound(sessions_->Describe(key.first, key.second).status())) {
        hub_.EndSession(key, grpc::Status::OK);
      }
    }
  }
}

bool MambaBevServer::Shutdown(absl::Time deadline) {
  {
    absl::MutexLock lock(&mu_);
    if (shut_down_ || server_ == nullptr) return true;
    shut_down_ = true;
  }
  SetServing(false);
  service_.BeginShutdown();
  const bool drained = batcher_ == nullptr || batcher_->Drain(deadline);
  service_.EndCalls(grpc::Status(grpc::StatusCode::UNAVAILABLE, "the server is shutting down"));
  // A drain that ran to (or past) its deadline must not cut off the results it just produced.
  const absl::Time flushed_by = absl::Now() + absl::Milliseconds(options_.result_flush_ms);
  service_.AwaitStreamsDone(flushed_by);
  server_->Shutdown(absl::ToChronoTime(std::max(deadline, flushed_by)));
  server_->Wait();
  stop_housekeeping_.Notify();
  if (housekeeping_.joinable()) housekeeping_.join();
  return drained;
}

}  // namespace mambabev::server
