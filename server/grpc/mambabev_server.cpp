#include "server/grpc/mambabev_server.h"

#include <unistd.h>

#include <algorithm>
#include <fstream>
#include <thread>
#include <utility>

#include <ATen/ATen.h>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/resource_quota.h>
#include <grpcpp/server_builder.h>

#include "absl/strings/str_cat.h"
#include "server/core/log.h"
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
  if (o.stream_window_bytes <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("stream_window_bytes must be positive; was ", o.stream_window_bytes));
  }
  if (o.max_streams_per_connection <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "max_streams_per_connection must be positive; was ", o.max_streams_per_connection));
  }
  if (o.transport_memory_bytes <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("transport_memory_bytes must be positive; was ", o.transport_memory_bytes));
  }
  if (o.result_flush_ms <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("result_flush_ms must be positive; was ", o.result_flush_ms));
  }
  if (o.housekeeping_interval_ms <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "housekeeping_interval_ms must be positive; was ", o.housekeeping_interval_ms));
  }
  absl::Status quotas = o.sessions.quotas.Validate();
  if (!quotas.ok()) return quotas;
  return ValidateServiceOptions(o.service);
}

// Upper bounds of one detection in a result (the C++ result, its message and its wire bytes
// together): with motion forecasts (6 modes x 6 points, global coordinates too), and without.
constexpr int64_t kMaxResultBytesPerForecastDetection = 4096;
constexpr int64_t kMaxResultBytesPerDetection = 512;

// What a client may make the transport hold: a fixed window per stream (no BDP growth), a
// stream count per connection, and one quota over everything gRPC allocates for reading.
void LimitTransportMemory(const ServerOptions& o, grpc::ServerBuilder* builder) {
  builder->AddChannelArgument(GRPC_ARG_HTTP2_BDP_PROBE, 0);
  builder->AddChannelArgument(GRPC_ARG_HTTP2_STREAM_LOOKAHEAD_BYTES, o.stream_window_bytes);
  builder->AddChannelArgument(GRPC_ARG_MAX_CONCURRENT_STREAMS, o.max_streams_per_connection);
  grpc::ResourceQuota quota("mambabev-transport");
  quota.Resize(static_cast<size_t>(o.transport_memory_bytes));
  builder->SetResourceQuota(quota);
}

// One batch of `batch` blank frames (zero images, every camera looking ahead) through `model`.
absl::Status WarmUp(InferenceModel& model, const PreprocessorOptions& images, int64_t cameras,
                    int batch) {
  // Ego (x ahead, y left, z up) to a pinhole camera looking along x, focal length half the width.
  const double f = images.image_width / 2.0;
  const Mat4 ego2img = {{{images.image_width / 2.0, -f, 0.0, 0.0},
                         {images.image_height / 2.0, 0.0, -f, 0.0},
                         {1.0, 0.0, 0.0, 0.0},
                         {0.0, 0.0, 0.0, 1.0}}};
  at::Tensor projection = at::empty({cameras, 4, 4});
  for (int64_t c = 0; c < cameras; ++c) {
    for (int r = 0; r < 4; ++r) {
      for (int k = 0; k < 4; ++k) projection[c][r][k] = ego2img[r][k];
    }
  }
  std::vector<ModelSample> samples(static_cast<size_t>(batch));
  for (int i = 0; i < batch; ++i) {
    samples[i].session_id = "warmup-" + std::to_string(i);
    samples[i].images = at::zeros({cameras, 3, images.image_height, images.image_width});
    samples[i].ego2img = projection;
  }
  absl::StatusOr<std::vector<ModelResult>> results = model.Run(samples);
  if (!results.ok()) {
    return absl::InternalError(absl::StrCat("warm-up batch failed: ", results.status().message()));
  }
  return absl::OkStatus();
}

// Resident memory of this process, bytes (0 where /proc is not readable).
int64_t ResidentBytes() {
  std::ifstream statm("/proc/self/statm");
  int64_t pages = 0, resident = 0;
  if (!(statm >> pages >> resident)) return 0;
  return resident * static_cast<int64_t>(sysconf(_SC_PAGESIZE));
}

}  // namespace

absl::StatusOr<std::unique_ptr<MambaBevServer>> MambaBevServer::Start(
    const ServerOptions& options, ServerObserver* observer, Clock* clock) {
  absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> credentials =
      ServerCredentialsFor(options.tls);
  if (!credentials.ok()) return credentials.status();
  absl::StatusOr<TenantAuthenticator> auth = TenantAuthenticator();
  if (!options.auth_tokens_file.empty()) {
    auth = TenantAuthenticator::FromTokensFile(options.auth_tokens_file);
    if (!auth.ok()) return auth.status();
  }
  // The tokens file's quotas override the ones given in the options, tenant by tenant.
  ServerOptions with_quotas = options;
  for (const auto& [tenant, quota] : auth->quota_overrides()) {
    with_quotas.sessions.quotas.overrides[tenant] = quota;
  }
  absl::Status valid = ValidateServerOptions(with_quotas);
  if (!valid.ok()) return valid;
  std::unique_ptr<MambaBevServer> server(
      new MambaBevServer(with_quotas, observer, clock, *std::move(auth)));
  grpc::EnableDefaultHealthCheckService(true);
  if (options.reflection) grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  builder.AddListeningPort(options.listen_address, *credentials, &server->port_);
  builder.SetMaxReceiveMessageSize(options.max_receive_message_bytes);
  LimitTransportMemory(options, &builder);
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
  const PreprocessorOptions image_options = PreprocessorOptions::FromModelConfig(config);
  absl::StatusOr<Preprocessor> preprocessor = Preprocessor::Create(image_options);
  if (!preprocessor.ok()) return preprocessor.status();
  if (options_.warmup) {
    absl::Status warm = WarmUp(*model, image_options, config.num_cameras,
                               options_.batcher.max_batch_size);
    if (!warm.ok()) return warm;
  }
  const StateLocation state_location = model->state_location();
  const bool state_in_host_memory = model->state_in_host_memory();
  SessionStoreOptions session_options = options_.sessions;
  session_options.bev_elements = config.bev_h * config.bev_w * config.embed_dims;
  absl::StatusOr<std::unique_ptr<SessionStore>> sessions =
      SessionStore::Create(session_options, clock_, &hub_);
  if (!sessions.ok()) return sessions.status();
  std::unique_ptr<SessionPersistence> persistence;
  if (options_.state_tier.backend) {
    SessionPersistenceOptions tier = options_.state_tier;
    tier.model_fingerprint = ModelFingerprint(config, weights_identity);
    tier.cells = config.bev_h * config.bev_w;
    tier.embed_dims = config.embed_dims;
    tier.ttl_ms = std::max<int64_t>(1, session_options.idle_ttl_us / 1000);
    absl::StatusOr<std::unique_ptr<SessionPersistence>> created =
        SessionPersistence::Create(std::move(tier), &hub_);
    if (!created.ok()) return created.status();
    persistence = *std::move(created);
  }
  absl::StatusOr<std::unique_ptr<Batcher>> batcher =
      Batcher::Create(options_.batcher, *std::move(validator), *std::move(preprocessor),
                      std::move(model), sessions->get(), &hub_, clock_, persistence.get());
  if (!batcher.ok()) return batcher.status();
  sessions_ = *std::move(sessions);
  persistence_ = std::move(persistence);
  batcher_ = *std::move(batcher);
  core_.batcher = batcher_.get();
  core_.sessions = sessions_.get();
  core_.model_info = ModelInfoToProto(
      MakeModelInfo(config, validator_options.camera_names, weights_identity),
      options_.batcher.max_batch_size);
  core_.model_info.set_state_bytes_per_session(session_options.state_bytes_per_session());
  core_.model_info.set_session_capacity(sessions_->capacity());
  core_.model_info.set_state_location(ToString(state_location));
  // Maps kept in device memory are bounded by max_state_bytes there, not in the process's memory.
  // The state tier holds up to max_pending_saves maps the store has replaced, plus the one being
  // encoded (its float16 copy and the encoded value, each at most one fp32 map's bytes).
  const int64_t tier_maps =
      persistence_ == nullptr ? 0 : int64_t{options_.state_tier.max_pending_saves} + 2;
  memory_bound_ = ComputeMemoryBound(
      config, image_options,
      (state_in_host_memory ? session_options.state_bytes_per_session() * int64_t{sessions_->capacity()}
                            : 0) +
          tier_maps * config.bev_h * config.bev_w * config.embed_dims * int64_t{4});
  hub_.OnMemoryBound(memory_bound_);
  hub_.OnSessionCapacity(sessions_->capacity());
  service_.Attach(&core_);
  attached_ = true;
  SetServing(true);
  return absl::OkStatus();
}

MemoryBound MambaBevServer::ComputeMemoryBound(const ModelConfig& config,
                                               const PreprocessorOptions& images,
                                               int64_t state_bytes_cap) const {
  MemoryBound bound;
  bound.base_bytes = ResidentBytes();
  bound.session_state_bytes = state_bytes_cap;
  // Frames held (the budget) and the messages gRPC has parsed whose OnReadDone is converting
  // them, one per callback thread running at once.
  const int64_t converting = 2 * std::max(1u, std::thread::hardware_concurrency());
  // And the decoded images (float32) of every frame queued or in the running batch.
  const int64_t decoded_bytes_per_frame = config.num_cameras * 3 * int64_t{images.image_height} *
                                          images.image_width * int64_t{sizeof(float)};
  bound.frame_bytes = options_.service.max_frame_bytes_held +
                      converting * int64_t{options_.max_receive_message_bytes} +
                      (options_.batcher.max_queued_frames + options_.batcher.max_batch_size) *
                          decoded_bytes_per_frame;
  bound.transport_bytes = options_.transport_memory_bytes;
  // Every stream at its in-flight limit with results of every detection.
  const int64_t per_detection = config.motion_head ? kMaxResultBytesPerForecastDetection
                                                   : kMaxResultBytesPerDetection;
  const int64_t per_result = config.max_detections * per_detection;
  bound.result_bytes = int64_t{options_.service.max_concurrent_streams} *
                       options_.service.max_frames_in_flight_per_stream * per_result;
  bound.viewer_bytes =
      options_.viewer_message_bytes + int64_t{options_.viewer_pending_results} * per_result;
  return bound;
}

MemoryBound MambaBevServer::memory_bound() const {
  absl::MutexLock lock(&mu_);
  return memory_bound_;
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
    for (const WatchHub::LatestResult& latest : hub_.LatestResults()) {
      const SessionKey& key = latest.first;
      if (absl::IsNotFound(sessions_->Describe(key.first, key.second).status())) {
        hub_.ForgetLatest(key, latest.second);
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
  const absl::Time start = absl::Now();
  Log(LogLevel::kInfo, "drain_start",
      {{"open_streams", service_.open_streams()},
       {"queued_frames", batcher_ == nullptr ? 0 : batcher_->queued_frames()},
       {"grace_ms", std::max<int64_t>(0, absl::ToInt64Milliseconds(deadline - start))}});
  DrainReport drain;
  const bool drained = batcher_ == nullptr || batcher_->Drain(deadline, &drain);
  if (persistence_ != nullptr) {
    const StateSaveReport saved = persistence_->SaveAll(sessions_->SnapshotAll(), deadline);
    Log(LogLevel::kInfo, "state_saved",
        {{"saved", saved.saved}, {"failed", saved.failed}, {"unsaved", saved.unsaved}});
  }
  service_.EndCalls(grpc::Status(grpc::StatusCode::UNAVAILABLE, "the server is shutting down"));
  // A drain that ran to (or past) its deadline must not cut off the results it just produced.
  const absl::Time flushed_by = absl::Now() + absl::Milliseconds(options_.result_flush_ms);
  service_.AwaitStreamsDone(flushed_by);
  server_->Shutdown(absl::ToChronoTime(std::max(deadline, flushed_by)));
  server_->Wait();
  stop_housekeeping_.Notify();
  if (housekeeping_.joinable()) housekeeping_.join();
  Log(LogLevel::kInfo, "drain_end",
      {{"in_time", drained},
       {"frames_pending", drain.frames_pending},
       {"frames_finished", drain.frames_finished},
       {"frames_unstarted", drain.frames_unstarted},
       {"frames_refused", service_.frames_refused_in_shutdown()},
       {"elapsed_ms", absl::ToInt64Milliseconds(absl::Now() - start)}});
  return drained;
}

}  // namespace mambabev::server
