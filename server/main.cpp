// build/bin/mambabev-server: serves MambaBEV over gRPC (proto/mambabev/v1/mambabev.proto).
//
// Starts listening at once (health NOT_SERVING), loads the model (the built-in trained model, a
// trained model directory, or a preset or JSON config with trained or seeded random weights),
// turns SERVING, and runs until SIGTERM or SIGINT; then health
// NOT_SERVING, drain (every accepted frame answered), shut down within --shutdown_grace_ms, exit 0.
// Every event goes to stderr as one log line (server/core/log.h; docs/operations.md, "Logs").
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <future>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <pthread.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "absl/flags/flag.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "base/command_line.h"
#include "model/core/allocator.h"
#include "server/core/mambabev_inference_model.h"
#include "server/core/log.h"
#include "server/core/model_loader.h"
#include "server/core/preprocessor.h"
#include "server/core/session_store.h"
#include "server/grpc/mambabev_server.h"
#include "server/metrics/metrics_http_server.h"
#include "server/metrics/prometheus_metrics.h"
#include "server/state/redis_state_backend.h"
#include "server/viewer/foxglove_viewer.h"
#include "server/viewer/viewer_observer.h"

ABSL_FLAG(std::string, listen, "0.0.0.0:50051", "gRPC address, HOST:PORT (port 0: any free port)");
ABSL_FLAG(std::string, server_id, "",
          "names this replica in every result (FrameResult.server_id); empty: the host name");
ABSL_FLAG(std::string, model, "",
          "trained model directory (config.json, model.safetensors); without --model, --preset, "
          "--config and --weights: the built-in trained model");
ABSL_FLAG(std::string, preset, "",
          "model preset: tiny, base, small, one of those with -e2e, or bevformer-tiny, "
          "bevformer-small, bevformer-base (ignored with --config; default small when --config "
          "is not given but --weights is)");
ABSL_FLAG(std::string, config, "", "model config JSON file (overrides --preset)");
ABSL_FLAG(std::string, weights, "", "safetensors weights; empty: seeded random weights");
ABSL_FLAG(uint64_t, seed, 0, "seed of the random weights when --weights is empty");
ABSL_FLAG(std::string, device, "cpu", "LibTorch device: cpu, cuda, cuda:N");
ABSL_FLAG(std::string, dtype, "float32",
          "network precision: float32, float16 (CUDA only) or bfloat16");
ABSL_FLAG(int, threads, 0, "LibTorch intra-op threads; 0: all cores");
ABSL_FLAG(int, preprocess_threads, 2, "threads decoding and normalising images");
ABSL_FLAG(int, max_batch_size, 4, "most frames per inference batch");
ABSL_FLAG(int64_t, max_queue_delay_us, 2000, "wait for a batch to fill after its first frame (us)");
ABSL_FLAG(int, max_queued_frames, 64, "admitted frames not yet in a batch, over all sessions");
ABSL_FLAG(int, max_queued_frames_per_session, 4, "admitted unfinished frames of one session");
ABSL_FLAG(int, max_sessions, 64, "most live sessions");
ABSL_FLAG(bool, print_capacity, false,
          "print the session capacity these flags give the model as JSON and exit (weights are "
          "not read)");
ABSL_FLAG(int, max_sessions_per_tenant, 0,
          "most live sessions of one tenant (0: no per-tenant limit); the tokens file may override");
ABSL_FLAG(int64_t, max_state_bytes_per_tenant, 0,
          "most BEV state bytes of one tenant's sessions (0: no per-tenant limit)");
ABSL_FLAG(int, max_queued_frames_per_tenant, 0,
          "most queued frames of one tenant (0: no per-tenant limit)");
ABSL_FLAG(int64_t, max_state_bytes, int64_t{1} << 30, "most bytes of BEV state over all sessions");
ABSL_FLAG(bool, fp16_state, false, "store BEV state as float16");
ABSL_FLAG(std::string, state_location, "device",
          "where sessions' BEV maps are kept: device (the model's; no copies per frame) or host "
          "(CPU memory; frees device memory)");
ABSL_FLAG(int64_t, session_idle_ttl_s, 60, "sessions idle longer are ended (s)");
ABSL_FLAG(std::string, session_state_redis, "",
          "HOST:PORT of a Redis server keeping sessions' state for other replicas: written on "
          "drain (and every --session_state_sync_every frames), read for an unknown session "
          "(empty: off)");
ABSL_FLAG(int, session_state_sync_every, 0,
          "with --session_state_redis: also write a session's state every N committed frames "
          "(0: only on drain)");
ABSL_FLAG(int64_t, session_state_timeout_ms, 200,
          "with --session_state_redis: deadline of each Redis connect and command (ms)");
ABSL_FLAG(std::string, when_full, "evict", "new session when full: evict (LRU idle) or refuse");
ABSL_FLAG(int64_t, max_history_gap_us, 2'000'000, "history resets beyond this time gap (us)");
ABSL_FLAG(double, max_history_jump_m, 20.0, "history resets beyond this ego jump (m)");
ABSL_FLAG(int, max_frames_in_flight_per_stream, 4, "unanswered frames read from one stream");
ABSL_FLAG(int64_t, overload_retry_delay_ms, 100, "retry hint sent with RESOURCE_EXHAUSTED (ms)");
ABSL_FLAG(int, max_message_bytes, 64 << 20, "largest request accepted (bytes)");
ABSL_FLAG(bool, reflection, false, "serve gRPC server reflection");
ABSL_FLAG(int64_t, shutdown_grace_ms, 10'000,
          "on SIGTERM: frames not started within this are answered UNAVAILABLE (ms); streams then "
          "get up to 2 s more to write their last results");
ABSL_FLAG(std::string, metrics_listen, "0.0.0.0:9464",
          "Prometheus /metrics address, HOST:PORT (empty: no metrics endpoint)");
ABSL_FLAG(std::string, viewer_listen, "",
          "live viewer address, HOST:PORT: the Foxglove WebSocket protocol and the viewer page at / "
          "(docs/viewer.md; empty: no viewer)");
ABSL_FLAG(int, max_viewers, 16, "with --viewer_listen: connected viewers at most (more: HTTP 503)");
ABSL_FLAG(int64_t, viewer_queue_bytes, int64_t{16} << 20,
          "with --viewer_listen: message bytes queued for one viewer; a message that would pass it "
          "is skipped for that viewer");
ABSL_FLAG(int, viewer_queue_messages, 16,
          "with --viewer_listen: messages queued for one viewer; a result finding them full is "
          "skipped for that viewer");
ABSL_FLAG(std::string, tls_cert_file, "", "server certificate chain, PEM (with --tls_key_file: TLS)");
ABSL_FLAG(std::string, tls_key_file, "", "server private key, PEM");
ABSL_FLAG(std::string, tls_client_ca_file, "",
          "CA bundle, PEM: clients must present a certificate it signed (mutual TLS)");
ABSL_FLAG(std::string, auth_tokens_file, "",
          "file of \"<token> <tenant>\" lines: calls need \"authorization: Bearer <token>\" "
          "(empty: no auth, tenant from x-mambabev-tenant metadata)");
ABSL_FLAG(int, max_concurrent_streams, 256, "open StreamScene calls; more get RESOURCE_EXHAUSTED");
ABSL_FLAG(int64_t, max_frame_bytes_held, int64_t{1} << 30,
          "encoded image bytes of frames read and not yet decoded, over all calls");
ABSL_FLAG(int, stream_window_bytes, 2 << 20,
          "HTTP/2 receive window of each stream: what a client may send ahead of the reads");
ABSL_FLAG(int, max_streams_per_connection, 32, "streams one connection may have open at once");
ABSL_FLAG(int64_t, transport_memory_bytes, int64_t{1} << 30,
          "gRPC resource quota: bytes its transport may hold for received data");
ABSL_FLAG(bool, warmup, true,
          "run one batch of blank frames before serving (first-frame latency; memory bound)");
ABSL_FLAG(double, max_session_fps, 50.0,
          "frames per second one session may send (a one-second burst); 0: no limit");
ABSL_FLAG(int, opencv_threads, 1,
          "threads of OpenCV's own pool for image resizing (1: each preprocessing thread resizes "
          "alone; 0: OpenCV's default, one per core)");
ABSL_FLAG(std::string, log_format, "text", "log lines on stderr: text or json (one object a line)");
ABSL_FLAG(std::string, log_level, "info", "least level logged: debug, info, warn or error");

namespace mambabev::server {
namespace {

// --server_id, or the host name when it is empty.
std::string ServerIdFromFlag() {
  const std::string flag = absl::GetFlag(FLAGS_server_id);
  if (!flag.empty()) return flag;
  char host[256] = {};
  return gethostname(host, sizeof(host) - 1) == 0 ? std::string(host) : std::string("unknown");
}

// --session_state_*: the Redis backend of the session state tier, or none.
absl::Status StateTierFromFlags(SessionPersistenceOptions* tier) {
  const std::string address = absl::GetFlag(FLAGS_session_state_redis);
  tier->sync_every_frames = absl::GetFlag(FLAGS_session_state_sync_every);
  if (tier->sync_every_frames < 0) {
    return InvalidFlagValue("session_state_sync_every", "a non-negative number of frames",
                            absl::StrCat(tier->sync_every_frames));
  }
  if (address.empty()) return absl::OkStatus();
  RedisStateOptions redis;
  redis.timeout_ms = absl::GetFlag(FLAGS_session_state_timeout_ms);
  if (redis.timeout_ms <= 0) {
    return InvalidFlagValue("session_state_timeout_ms", "positive milliseconds",
                            absl::StrCat(redis.timeout_ms));
  }
  absl::Status parsed = ParseRedisAddress(address, &redis);
  if (!parsed.ok()) return InvalidFlagValue("session_state_redis", "HOST:PORT", address);
  tier->backend = [redis] { return std::make_unique<RedisStateBackend>(redis); };
  return absl::OkStatus();
}

absl::StatusOr<ServerOptions> OptionsFromFlags() {
  ServerOptions o;
  o.listen_address = absl::GetFlag(FLAGS_listen);
  o.max_receive_message_bytes = absl::GetFlag(FLAGS_max_message_bytes);
  o.reflection = absl::GetFlag(FLAGS_reflection);
  o.warmup = absl::GetFlag(FLAGS_warmup);
  o.stream_window_bytes = absl::GetFlag(FLAGS_stream_window_bytes);
  o.max_streams_per_connection = absl::GetFlag(FLAGS_max_streams_per_connection);
  o.transport_memory_bytes = absl::GetFlag(FLAGS_transport_memory_bytes);
  o.service.max_frame_bytes_held = absl::GetFlag(FLAGS_max_frame_bytes_held);
  o.tls.cert_file = absl::GetFlag(FLAGS_tls_cert_file);
  o.tls.key_file = absl::GetFlag(FLAGS_tls_key_file);
  o.tls.client_ca_file = absl::GetFlag(FLAGS_tls_client_ca_file);
  o.auth_tokens_file = absl::GetFlag(FLAGS_auth_tokens_file);
  o.service.max_concurrent_streams = absl::GetFlag(FLAGS_max_concurrent_streams);
  o.sessions.max_frames_per_second = absl::GetFlag(FLAGS_max_session_fps);
  o.service.max_frames_in_flight_per_stream = absl::GetFlag(FLAGS_max_frames_in_flight_per_stream);
  o.service.overload_retry_delay_ms = absl::GetFlag(FLAGS_overload_retry_delay_ms);
  o.batcher.max_batch_size = absl::GetFlag(FLAGS_max_batch_size);
  o.batcher.max_queue_delay_us = absl::GetFlag(FLAGS_max_queue_delay_us);
  o.batcher.max_queued_frames = absl::GetFlag(FLAGS_max_queued_frames);
  o.batcher.max_queued_frames_per_session = absl::GetFlag(FLAGS_max_queued_frames_per_session);
  o.batcher.preprocess_threads = absl::GetFlag(FLAGS_preprocess_threads);
  o.batcher.server_id = ServerIdFromFlag();
  o.sessions.max_sessions = absl::GetFlag(FLAGS_max_sessions);
  o.sessions.max_state_bytes = absl::GetFlag(FLAGS_max_state_bytes);
  o.sessions.quotas.defaults.max_sessions = absl::GetFlag(FLAGS_max_sessions_per_tenant);
  o.sessions.quotas.defaults.max_state_bytes = absl::GetFlag(FLAGS_max_state_bytes_per_tenant);
  o.sessions.quotas.defaults.max_queued_frames = absl::GetFlag(FLAGS_max_queued_frames_per_tenant);
  o.sessions.fp16_state = absl::GetFlag(FLAGS_fp16_state);
  o.sessions.idle_ttl_us = absl::GetFlag(FLAGS_session_idle_ttl_s) * 1'000'000;
  o.sessions.max_history_gap_us = absl::GetFlag(FLAGS_max_history_gap_us);
  o.sessions.max_history_jump_m = absl::GetFlag(FLAGS_max_history_jump_m);
  if (!StateLocationFromName(absl::GetFlag(FLAGS_state_location)).has_value()) {
    return InvalidFlagValue("state_location", "device or host", absl::GetFlag(FLAGS_state_location));
  }
  absl::Status tier = StateTierFromFlags(&o.state_tier);
  if (!tier.ok()) return tier;
  const std::string when_full = absl::GetFlag(FLAGS_when_full);
  if (when_full == "evict") {
    o.sessions.when_full = SessionsFullPolicy::kEvictLruIdle;
  } else if (when_full == "refuse") {
    o.sessions.when_full = SessionsFullPolicy::kRefuseNew;
  } else {
    return InvalidFlagValue("when_full", "evict or refuse", when_full);
  }
  return o;
}

// The start-up summary, once serving: the model, its threads and every limit; and a warning when
// --max_state_bytes holds fewer sessions than --max_sessions.
void LogServing(const ServerOptions& o, const MambaBevServer& server, int opencv_threads) {
  const v1::ModelInfo& m = *server.model_info();
  const MemoryBound bound = server.memory_bound();
  const int capacity = server.sessions()->capacity();
  const int64_t per_session = m.state_bytes_per_session();
  MambaBevModelOptions model_threads;
  model_threads.intra_op_threads = absl::GetFlag(FLAGS_threads);
  Log(LogLevel::kInfo, "serving",
      {{"port", server.port()},
       {"model", m.preset()},
       {"weights", m.weights_id()},
       {"random_weights", m.random_weights()},
       {"cameras", m.num_cameras()},
       {"input", absl::StrCat(m.input_width(), "x", m.input_height())},
       {"content", absl::StrCat(m.content_width(), "x", m.content_height())},
       {"bev", absl::StrCat(m.bev_w(), "x", m.bev_h(), "x", m.embed_dims())},
       {"device", absl::GetFlag(FLAGS_device)},
       {"dtype", absl::GetFlag(FLAGS_dtype)},
       {"torch_threads", model_threads.EffectiveIntraOpThreads()},
       {"preprocess_threads", o.batcher.preprocess_threads},
       {"opencv_threads", opencv_threads},
       {"max_batch_size", o.batcher.max_batch_size},
       {"max_queue_delay_us", o.batcher.max_queue_delay_us},
       {"max_queued_frames", o.batcher.max_queued_frames},
       {"max_queued_frames_per_session", o.batcher.max_queued_frames_per_session},
       {"session_capacity", capacity},
       {"max_sessions", o.sessions.max_sessions},
       {"max_state_bytes", o.sessions.max_state_bytes},
       {"state_bytes_per_session", per_session},
       {"fp16_state", o.sessions.fp16_state},
       {"idle_ttl_s", o.sessions.idle_ttl_us / 1'000'000},
       {"when_full", absl::GetFlag(FLAGS_when_full)},
       {"max_frames_in_flight_per_stream", o.service.max_frames_in_flight_per_stream},
       {"max_concurrent_streams", o.service.max_concurrent_streams},
       {"max_message_bytes", o.max_receive_message_bytes},
       {"max_session_fps", o.sessions.max_frames_per_second},
       {"reflection", o.reflection},
       {"tls", o.tls.cert_file.empty() ? "off" : (o.tls.client_ca_file.empty() ? "on" : "mutual")},
       {"auth", o.auth_tokens_file.empty() ? "off" : "bearer_tokens"},
       {"memory_bound_bytes", bound.total_bytes()},
       {"memory_base_bytes", bound.base_bytes},
       {"memory_state_bytes", bound.session_state_bytes},
       {"memory_frame_bytes", bound.frame_bytes},
       {"memory_transport_bytes", bound.transport_bytes},
       {"memory_result_bytes", bound.result_bytes},
       {"memory_viewer_bytes", bound.viewer_bytes}});
  if (capacity < o.sessions.max_sessions) {
    Log(LogLevel::kWarn, "session_capacity_limited",
        {{"session_capacity", capacity},
         {"limit", "max_state_bytes"},
         {"max_state_bytes", o.sessions.max_state_bytes},
         {"state_bytes_per_session", per_session},
         {"max_sessions", o.sessions.max_sessions},
         {"reason", absl::StrCat("--max_state_bytes holds ", capacity, " sessions of ",
                                 per_session, " bytes, fewer than --max_sessions")}});
  }
}

// --model; else --preset / --config / --weights; else the built-in trained model.
absl::StatusOr<ModelLoaderOptions> LoaderOptionsFromFlags() {
  ModelLoaderOptions loader;
  loader.model_dir = absl::GetFlag(FLAGS_model);
  loader.preset = absl::GetFlag(FLAGS_preset);
  loader.config_path = absl::GetFlag(FLAGS_config);
  loader.weights_path = absl::GetFlag(FLAGS_weights);
  loader.seed = absl::GetFlag(FLAGS_seed);
  const bool explicit_model =
      !loader.preset.empty() || !loader.config_path.empty() || !loader.weights_path.empty();
  if (!loader.model_dir.empty() && explicit_model) {
    return UsageError("model", "--model excludes --preset, --config and --weights");
  }
  if (loader.model_dir.empty() && !explicit_model) loader.model_dir = DefaultModelDir();
  if (loader.preset.empty()) loader.preset = "small";
  return loader;
}

// A refused command line or flag value, logged with the flag it names; returns the exit code of a
// usage error.
int RefuseConfiguration(const absl::Status& status) {
  Log(LogLevel::kError, "config_refused",
      {{"flag", RefusedArgument(status)}, {"reason", std::string(status.message())}});
  return kExitUsageError;
}

// --print_capacity: the session capacity `o` gives the model's config, as one JSON object on
// stdout; the flags and config are checked as serving would check them, and no weights are read.
// Returns the exit code: 0, or 2 for a refused config or limit.
int PrintCapacity(const ServerOptions& o) {
  absl::StatusOr<ModelLoaderOptions> loader = LoaderOptionsFromFlags();
  if (!loader.ok()) return RefuseConfiguration(loader.status());
  absl::StatusOr<ModelConfig> config = LoadModelConfig(*loader);
  if (!config.ok()) return RefuseConfiguration(config.status());
  SessionStoreOptions sessions = o.sessions;
  sessions.reap_interval_us = 0;
  sessions.bev_elements = config->bev_h * config->bev_w * config->embed_dims;
  absl::StatusOr<std::unique_ptr<SessionStore>> store = SessionStore::Create(sessions);
  if (!store.ok()) return RefuseConfiguration(store.status());
  const int capacity = (*store)->capacity();
  nlohmann::json report = {
      {"model", config->name},
      {"state_bytes_per_session", sessions.state_bytes_per_session()},
      {"max_sessions", sessions.max_sessions},
      {"max_state_bytes", sessions.max_state_bytes},
      {"session_capacity", capacity},
      {"bound_by", capacity < sessions.max_sessions ? "max_state_bytes" : "max_sessions"}};
  std::cout << report.dump() << "\n";
  return 0;
}

// Loads the model and attaches it (warm-up included).
absl::Status LoadAndAttach(MambaBevServer& server, const ModelLoaderOptions& loader) {
  absl::StatusOr<LoadedModel> loaded = LoadModel(loader);
  if (!loaded.ok()) return loaded.status();
  const ModelConfig config = loaded->config;
  const std::string identity = loaded->weights_identity;
  MambaBevModelOptions model_options;
  model_options.intra_op_threads = absl::GetFlag(FLAGS_threads);
  model_options.device = absl::GetFlag(FLAGS_device);
  model_options.dtype = absl::GetFlag(FLAGS_dtype);
  model_options.state_location = *StateLocationFromName(absl::GetFlag(FLAGS_state_location));
  absl::StatusOr<std::unique_ptr<MambaBevInferenceModel>> model =
      MambaBevInferenceModel::Create(*std::move(loaded), model_options);
  if (!model.ok()) return model.status();
  return server.AttachModel(*std::move(model), config, identity);
}

// LoadAndAttach between a model_load_start line and a model_load_end or model_load_failed one
// with the seconds it took. Runs on the loader thread of LoadOrStop, which exits before serving
// starts (openmp_pools.h: the worker's OpenMP pool must be the process's only one).
absl::Status LoadAndAttachLogged(MambaBevServer& server, const ModelLoaderOptions& loader) {
  Log(LogLevel::kInfo, "model_load_start",
      {{"model_dir", loader.model_dir},
       {"preset", loader.model_dir.empty() && loader.config_path.empty() ? loader.preset : ""},
       {"config", loader.config_path},
       {"weights", loader.weights_path},
       {"device", absl::GetFlag(FLAGS_device)},
       {"dtype", absl::GetFlag(FLAGS_dtype)}});
  const absl::Time start = absl::Now();
  const absl::Status attached = LoadAndAttach(server, loader);
  const double elapsed_s = std::round(absl::ToDoubleSeconds(absl::Now() - start) * 1e3) / 1e3;
  if (attached.ok()) {
    Log(LogLevel::kInfo, "model_load_end", {{"elapsed_s", elapsed_s}});
  } else {
    Log(LogLevel::kError, "model_load_failed",
        {{"elapsed_s", elapsed_s}, {"error", attached.ToString()}});
  }
  return attached;
}

// "SIGTERM", "SIGINT", or the number.
std::string SignalName(int signal_number) {
  switch (signal_number) {
    case SIGTERM: return "SIGTERM";
    case SIGINT: return "SIGINT";
  }
  return absl::StrCat(signal_number);
}

// Runs LoadAndAttachLogged on a thread of its own while this thread waits for one of `signals`
// (blocked in every thread). A signal during the load shuts the server down and ends the process
// with exit 0, without waiting for the load: until the model is attached the service answers
// UNAVAILABLE, so nothing has been accepted and Shutdown returns at once (and the attach, should
// it come, fails); a model attached meanwhile (the load was finishing) has its frames drained as
// after a signal while serving (Shutdown waits for an attach under way, warm-up included).
// Otherwise returns the load's status, the loader thread joined (its OpenMP pool gone).
absl::Status LoadOrStop(MambaBevServer& server, const ModelLoaderOptions& loader_options,
                        const sigset_t& signals) {
  std::promise<absl::Status> done;
  std::future<absl::Status> result = done.get_future();
  std::thread loader([&server, &loader_options, &done] {
    done.set_value(LoadAndAttachLogged(server, loader_options));
  });
  const timespec poll = {0, 50'000'000};  // 50 ms
  while (result.wait_for(std::chrono::seconds(0)) != std::future_status::ready) {
    const int signal_number = sigtimedwait(&signals, nullptr, &poll);
    if (signal_number > 0) {
      Log(LogLevel::kInfo, "signal_received", {{"signal", SignalName(signal_number)}});
      server.Shutdown(absl::Now() + absl::Milliseconds(absl::GetFlag(FLAGS_shutdown_grace_ms)));
      Log(LogLevel::kWarn, "stopped_during_model_load", {{"signal", SignalName(signal_number)}});
      std::_Exit(0);
    }
  }
  loader.join();
  return result.get();
}

// --viewer_listen and its limits (with --auth_tokens_file's tokens); none when the flag is empty.
std::optional<ViewerOptions> ViewerOptionsFromFlags() {
  ViewerOptions options;
  options.listen_address = absl::GetFlag(FLAGS_viewer_listen);
  if (options.listen_address.empty()) return std::nullopt;
  options.max_viewers = absl::GetFlag(FLAGS_max_viewers);
  options.max_queued_messages = absl::GetFlag(FLAGS_viewer_queue_messages);
  options.max_queued_bytes = absl::GetFlag(FLAGS_viewer_queue_bytes);
  options.auth_tokens_file = absl::GetFlag(FLAGS_auth_tokens_file);
  return options;
}

// The live viewer of `options`, its metrics in `registry`; null without options. Its memory goes
// into `server`'s bound.
absl::StatusOr<std::unique_ptr<FoxgloveViewer>> StartViewer(
    const std::optional<ViewerOptions>& options, prometheus::Registry* registry,
    ServerOptions* server) {
  if (!options.has_value()) return nullptr;
  server->viewer_message_bytes = ViewerMessageBytesBound(*options);
  server->viewer_pending_results = options->max_pending_results;
  return FoxgloveViewer::Start(*options, registry);
}

// A part that could not start (`component`: grpc, metrics, viewer); returns the exit code.
int StartFailed(const char* component, const absl::Status& status) {
  Log(LogLevel::kError, "start_failed", {{"component", component}, {"error", status.ToString()}});
  return 1;
}

// The log's format and level from the arguments as given, before they are parsed, so that even a
// usage error is logged as asked; a value that names no format or level is left to the parse's
// check (ConfigureLogFromFlags).
void ConfigureLogFromArguments(const std::vector<std::string>& args) {
  LogFormat format = LogFormat::kText;
  LogLevel level = LogLevel::kInfo;
  for (const std::string& arg : args) {
    if (absl::StartsWith(arg, "--log_format=")) {
      format = LogFormatNamed(arg.substr(arg.find('=') + 1)).value_or(format);
    } else if (absl::StartsWith(arg, "--log_level=")) {
      level = LogLevelNamed(arg.substr(arg.find('=') + 1)).value_or(level);
    }
  }
  ConfigureLog(format, level);
}

// --log_format and --log_level as parsed: INVALID_ARGUMENT naming the flag for a value that names
// no format or level.
absl::Status ConfigureLogFromFlags() {
  const std::string format_name = absl::GetFlag(FLAGS_log_format);
  const std::string level_name = absl::GetFlag(FLAGS_log_level);
  const std::optional<LogFormat> format = LogFormatNamed(format_name);
  if (!format.has_value()) return InvalidFlagValue("log_format", "text or json", format_name);
  const std::optional<LogLevel> level = LogLevelNamed(level_name);
  if (!level.has_value()) {
    return InvalidFlagValue("log_level", "debug, info, warn or error", level_name);
  }
  ConfigureLog(*format, *level);
  return absl::OkStatus();
}

int Run() {
  // Signals are taken by sigwait below only: block them before any thread starts.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  absl::StatusOr<ServerOptions> options = OptionsFromFlags();
  if (!options.ok()) return RefuseConfiguration(options.status());
  absl::StatusOr<ModelLoaderOptions> loader = LoaderOptionsFromFlags();
  if (!loader.ok()) return RefuseConfiguration(loader.status());
  const int opencv_flag = absl::GetFlag(FLAGS_opencv_threads);
  absl::StatusOr<int> opencv_threads = SetOpenCvThreads(opencv_flag);
  if (!opencv_threads.ok()) {
    return RefuseConfiguration(
        InvalidFlagValue("opencv_threads", "a non-negative integer", absl::StrCat(opencv_flag)));
  }
  if (absl::GetFlag(FLAGS_print_capacity)) return PrintCapacity(*options);
  PrometheusMetrics metrics;
  std::unique_ptr<MetricsHttpServer> metrics_endpoint;
  const std::string metrics_listen = absl::GetFlag(FLAGS_metrics_listen);
  if (!metrics_listen.empty()) {
    absl::StatusOr<std::unique_ptr<MetricsHttpServer>> endpoint =
        MetricsHttpServer::Serve(metrics_listen, metrics.registry(),
                                 [&metrics] { return metrics.serving(); });
    if (!endpoint.ok()) return StartFailed("metrics", endpoint.status());
    metrics_endpoint = *std::move(endpoint);
    Log(LogLevel::kInfo, "metrics_listening",
        {{"port", metrics_endpoint->port()}, {"path", "/metrics"}});
  }
  absl::StatusOr<std::unique_ptr<FoxgloveViewer>> viewer =
      StartViewer(ViewerOptionsFromFlags(), metrics.registry().get(), &*options);
  if (!viewer.ok()) return StartFailed("viewer", viewer.status());
  std::optional<ViewerObserver> viewer_observer;
  if (*viewer != nullptr) {
    viewer_observer.emplace(viewer->get(), &metrics);
    Log(LogLevel::kInfo, "viewer_listening", {{"port", (*viewer)->port()}, {"path", "/"}});
  }
  ServerObserver* observer = &metrics;
  if (viewer_observer) observer = &*viewer_observer;
  absl::StatusOr<std::unique_ptr<MambaBevServer>> server =
      MambaBevServer::Start(*options, observer);
  if (!server.ok()) return StartFailed("grpc", server.status());
  Log(LogLevel::kInfo, "listening", {{"port", (*server)->port()}});
  absl::Status attached = LoadOrStop(**server, *loader, signals);
  if (!attached.ok()) {
    (*server)->Shutdown(absl::Now());
    return 1;
  }
  const v1::ModelInfo& info = *(*server)->model_info();
  metrics.SetModelInfo({info.preset(), info.weights_id(), absl::GetFlag(FLAGS_device)});
  LogServing(*options, **server, *opencv_threads);
  int signal_number = 0;
  sigwait(&signals, &signal_number);
  Log(LogLevel::kInfo, "signal_received", {{"signal", SignalName(signal_number)}});
  (*server)->Shutdown(absl::Now() + absl::Milliseconds(absl::GetFlag(FLAGS_shutdown_grace_ms)));
  return 0;
}

}  // namespace
}  // namespace mambabev::server

int main(int argc, char** argv) {
  mambabev::KeepLargeAllocationsInHeap();  // before any thread starts
  const mambabev::CommandSpec spec{
      "mambabev-server",
      "  mambabev-server [--model=DIR | --preset=NAME | --config=FILE] [--listen=HOST:PORT] ...\n"
      "Serves MambaBEV over gRPC (docs/operations.md).\n",
      mambabev::FlagsDefinedIn(__FILE__),
      {}};
  const std::vector<std::string> args = mambabev::Arguments(argc, argv);
  mambabev::server::ConfigureLogFromArguments(args);
  const absl::StatusOr<mambabev::ParsedCommandLine> parsed = mambabev::ParseCommandLine(spec, args);
  if (!parsed.ok()) return mambabev::server::RefuseConfiguration(parsed.status());
  if (parsed->help) {
    std::cout << mambabev::CommandHelp(spec);
    return 0;
  }
  if (const absl::Status log = mambabev::server::ConfigureLogFromFlags(); !log.ok()) {
    return mambabev::server::RefuseConfiguration(log);
  }
  return mambabev::server::Run();
}
