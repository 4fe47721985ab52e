// build/bin/mambabev-server: serves MambaBEV over gRPC (proto/mambabev/v1/mambabev.proto).
//
// Starts listening at once (health NOT_SERVING), loads the model (the built-in trained model, a
// trained model directory, or a preset or JSON config with trained or seeded random weights),
// turns SERVING, and runs until SIGTERM or SIGINT; then health
// NOT_SERVING, drain (every accepted frame answered), shut down within --shutdown_grace_ms, exit 0.
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <future>
#include <iostream>
#include <memory>
#include <optional>
#include <string>
#include <thread>

#include <pthread.h>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/time/clock.h"
#include "base/command_line.h"
#include "model/core/allocator.h"
#include "server/core/mambabev_inference_model.h"
#include "server/core/model_loader.h"
#include "server/core/session_store.h"
#include "server/grpc/mambabev_server.h"
#include "server/metrics/metrics_http_server.h"
#include "server/metrics/prometheus_metrics.h"

ABSL_FLAG(std::string, listen, "0.0.0.0:50051", "gRPC address, HOST:PORT (port 0: any free port)");
ABSL_FLAG(std::string, server_id, "",
          "names this replica in every result (FrameResult.server_id); empty: the host name");
ABSL_FLAG(std::string, model, "",
          "trained model directory (config.json, model.safetensors); without --model, --preset, "
          "--config and --weights: the built-in trained model");
ABSL_FLAG(std::string, preset, "",
          "model preset: tiny, base, small, or one with -e2e (ignored with --config; default "
          "small when --config is not given but --weights is)");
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

namespace mambabev::server {
namespace {

// --server_id, or the host name when it is empty.
std::string ServerIdFromFlag() {
  const std::string flag = absl::GetFlag(FLAGS_server_id);
  if (!flag.empty()) return flag;
  char host[256] = {};
  return gethostname(host, sizeof(host) - 1) == 0 ? std::string(host) : std::string("unknown");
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
    return absl::InvalidArgumentError(absl::StrCat("--state_location must be device or host; was \"",
                                                   absl::GetFlag(FLAGS_state_location), "\""));
  }
  const std::string when_full = absl::GetFlag(FLAGS_when_full);
  if (when_full == "evict") {
    o.sessions.when_full = SessionsFullPolicy::kEvictLruIdle;
  } else if (when_full == "refuse") {
    o.sessions.when_full = SessionsFullPolicy::kRefuseNew;
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("--when_full must be evict or refuse; was \"", when_full, "\""));
  }
  return o;
}

long long Mb(int64_t bytes) { return static_cast<long long>(bytes >> 20); }

void PrintSummary(const ServerOptions& o, const MambaBevServer& server) {
  const v1::ModelInfo& m = *server.model_info();
  const MemoryBound bound = server.memory_bound();
  std::fprintf(stderr,
               "mambabev-server listening on port %d\n"
               "  model      %s, %d cameras (%s), input %dx%d (content %dx%d), BEV %dx%d x %d, "
               "on %s in %s\n"
               "  weights    %s%s\n"
               "  batching   max_batch_size=%d max_queue_delay_us=%lld max_queued_frames=%d "
               "per_session=%d preprocess_threads=%d\n"
               "  sessions   max=%d max_state_bytes=%lld (%lld per session%s) idle_ttl_s=%lld "
               "when_full=%s\n"
               "  streams    max_frames_in_flight=%d max_message_bytes=%d reflection=%s "
               "max_concurrent_streams=%d max_session_fps=%g\n"
               "  security   tls=%s auth=%s\n"
               "  memory     bound %lld MB (base %lld + state %lld + frames %lld + transport %lld "
               "+ results %lld MB)\n",
               server.port(), m.preset().c_str(), m.num_cameras(),
               absl::StrJoin(m.camera_names(), ",").c_str(), m.input_width(), m.input_height(),
               m.content_width(), m.content_height(), m.bev_w(), m.bev_h(), m.embed_dims(),
               absl::GetFlag(FLAGS_device).c_str(), absl::GetFlag(FLAGS_dtype).c_str(),
               m.weights_id().c_str(),
               m.random_weights() ? "  (RANDOM weights: detections are meaningless)" : "",
               o.batcher.max_batch_size, static_cast<long long>(o.batcher.max_queue_delay_us),
               o.batcher.max_queued_frames, o.batcher.max_queued_frames_per_session,
               o.batcher.preprocess_threads, o.sessions.max_sessions,
               static_cast<long long>(o.sessions.max_state_bytes),
               static_cast<long long>(m.state_bytes_per_session()),
               o.sessions.fp16_state ? ", fp16" : "",
               static_cast<long long>(o.sessions.idle_ttl_us / 1'000'000),
               absl::GetFlag(FLAGS_when_full).c_str(), o.service.max_frames_in_flight_per_stream,
               o.max_receive_message_bytes, o.reflection ? "on" : "off",
               o.service.max_concurrent_streams, o.sessions.max_frames_per_second,
               o.tls.cert_file.empty() ? "off" : (o.tls.client_ca_file.empty() ? "on" : "mutual"),
               o.auth_tokens_file.empty() ? "off (tenant from metadata)" : "bearer tokens",
               Mb(bound.total_bytes()), Mb(bound.base_bytes), Mb(bound.session_state_bytes),
               Mb(bound.frame_bytes), Mb(bound.transport_bytes), Mb(bound.result_bytes));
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
    return absl::InvalidArgumentError("--model excludes --preset, --config and --weights");
  }
  if (loader.model_dir.empty() && !explicit_model) loader.model_dir = DefaultModelDir();
  if (loader.preset.empty()) loader.preset = "small";
  return loader;
}

// --print_capacity: the session capacity `o` gives the model's config, as one JSON object on
// stdout; the flags and config are checked as serving would check them, and no weights are read.
// Returns the exit code: 0, or 2 for a refused config or limit.
int PrintCapacity(const ServerOptions& o) {
  auto refused = [](const absl::Status& status) {
    std::fprintf(stderr, "mambabev-server: %s\n", status.ToString().c_str());
    return 2;
  };
  absl::StatusOr<ModelLoaderOptions> loader = LoaderOptionsFromFlags();
  if (!loader.ok()) return refused(loader.status());
  absl::StatusOr<ModelConfig> config = LoadModelConfig(*loader);
  if (!config.ok()) return refused(config.status());
  SessionStoreOptions sessions = o.sessions;
  sessions.reap_interval_us = 0;
  sessions.bev_elements = config->bev_h * config->bev_w * config->embed_dims;
  absl::StatusOr<std::unique_ptr<SessionStore>> store = SessionStore::Create(sessions);
  if (!store.ok()) return refused(store.status());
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

// Loads the model and attaches it (warm-up included). Runs on the loader thread of
// LoadOrStop, which exits before serving starts (openmp_pools.h: the worker's OpenMP pool must
// be the process's only one).
absl::Status LoadAndAttach(MambaBevServer& server) {
  absl::StatusOr<ModelLoaderOptions> loader = LoaderOptionsFromFlags();
  if (!loader.ok()) return loader.status();
  absl::StatusOr<LoadedModel> loaded = LoadModel(*loader);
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

// Runs LoadAndAttach on a thread of its own while this thread waits for one of `signals`
// (blocked in every thread). A signal during the load ends the process at once with exit 0,
// without waiting for the load: nothing has been accepted yet, since the service answers
// UNAVAILABLE until a model is attached. Otherwise returns the load's status, the loader thread
// joined (its OpenMP pool gone).
absl::Status LoadOrStop(MambaBevServer& server, const sigset_t& signals) {
  std::promise<absl::Status> done;
  std::future<absl::Status> result = done.get_future();
  std::thread loader([&server, &done] { done.set_value(LoadAndAttach(server)); });
  const timespec poll = {0, 50'000'000};  // 50 ms
  while (result.wait_for(std::chrono::seconds(0)) != std::future_status::ready) {
    const int signal_number = sigtimedwait(&signals, nullptr, &poll);
    if (signal_number > 0) {
      std::fprintf(stderr, "mambabev-server: signal %d while loading the model; stopped\n",
                   signal_number);
      std::fflush(stderr);
      std::_Exit(0);
    }
  }
  loader.join();
  return result.get();
}

int Run() {
  // Signals are taken by sigwait below only: block them before any thread starts.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  absl::StatusOr<ServerOptions> options = OptionsFromFlags();
  if (!options.ok()) {
    std::fprintf(stderr, "mambabev-server: %s\n", options.status().ToString().c_str());
    return 2;
  }
  if (absl::GetFlag(FLAGS_print_capacity)) return PrintCapacity(*options);
  PrometheusMetrics metrics;
  std::unique_ptr<MetricsHttpServer> metrics_endpoint;
  const std::string metrics_listen = absl::GetFlag(FLAGS_metrics_listen);
  if (!metrics_listen.empty()) {
    absl::StatusOr<std::unique_ptr<MetricsHttpServer>> endpoint =
        MetricsHttpServer::Serve(metrics_listen, metrics.registry(),
                                 [&metrics] { return metrics.serving(); });
    if (!endpoint.ok()) {
      std::fprintf(stderr, "mambabev-server: %s\n", endpoint.status().ToString().c_str());
      return 1;
    }
    metrics_endpoint = *std::move(endpoint);
    std::fprintf(stderr, "mambabev-server: metrics on port %d (/metrics)\n",
                 metrics_endpoint->port());
  }
  absl::StatusOr<std::unique_ptr<MambaBevServer>> server =
      MambaBevServer::Start(*options, &metrics);
  if (!server.ok()) {
    std::fprintf(stderr, "mambabev-server: %s\n", server.status().ToString().c_str());
    return 1;
  }
  std::fprintf(stderr, "mambabev-server: listening on port %d, loading the model...\n",
               (*server)->port());
  absl::Status attached = LoadOrStop(**server, signals);
  if (!attached.ok()) {
    std::fprintf(stderr, "mambabev-server: %s\n", attached.ToString().c_str());
    (*server)->Shutdown(absl::Now());
    return 1;
  }
  const v1::ModelInfo& info = *(*server)->model_info();
  metrics.SetModelInfo({info.preset(), info.weights_id(), absl::GetFlag(FLAGS_device)});
  PrintSummary(*options, **server);
  int signal_number = 0;
  sigwait(&signals, &signal_number);
  std::fprintf(stderr, "mambabev-server: signal %d, draining and shutting down\n", signal_number);
  const bool drained = (*server)->Shutdown(
      absl::Now() + absl::Milliseconds(absl::GetFlag(FLAGS_shutdown_grace_ms)));
  std::fprintf(stderr, "mambabev-server: stopped (%s)\n",
               drained ? "every accepted frame answered" : "drain deadline passed");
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
  mambabev::ParsedCommandLine parsed;
  if (const std::optional<int> exit_code = mambabev::HandleCommandLine(
          spec, mambabev::Arguments(argc, argv), std::cout, std::cerr, &parsed)) {
    return *exit_code;
  }
  return mambabev::server::Run();
}
