// The whole serving process minus flag parsing: a gRPC server (the MambaBEV service, the default
// health service, optional reflection) over the server core (session store, batcher, worker).
//
// Lifecycle:
//   Start(options)  listens; health NOT_SERVING; every RPC answers UNAVAILABLE "loading".
//   AttachModel()   builds the core around the loaded model; health SERVING.
//   Shutdown(t)     health NOT_SERVING; new frames UNAVAILABLE; the batcher drains (every accepted
//                   frame gets its result, or UNAVAILABLE if it had not started by `t`); open
//                   streams finish UNAVAILABLE after their results, given up to
//                   result_flush_ms past the drain to write them; grpc::Server::Shutdown then
//                   cancels whatever is left. With the session state tier, every session's
//                   snapshot is written after the drain and before the listener closes (so a
//                   client that reaches another replica finds it), within `t`. Logs drain_start
//                   (open streams, queued frames), state_saved (saved, failed, unsaved) and
//                   drain_end (frames finished, answered UNAVAILABLE unstarted, refused;
//                   elapsed). Called by the destructor if not before.
// A housekeeping thread turns health NOT_SERVING when the worker breaks (Batcher::status), ends
// WatchSession calls of sessions that no longer exist (a session ending between a call's check
// and its registration; the hub ends the others at once) and drops the watch hub's latest result
// of such sessions (a result whose frame ran while its session ended), every
// housekeeping_interval_ms.
//
// Threading: AttachModel, Shutdown and the accessors may be called from any thread; Shutdown once.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <thread>

#include <grpcpp/server.h>

#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/synchronization/notification.h"
#include "absl/time/time.h"
#include "model/core/config.h"
#include "server/core/batcher.h"
#include "server/core/clock.h"
#include "server/core/frame_validator.h"
#include "server/core/inference_model.h"
#include "server/core/preprocessor.h"
#include "server/core/server_observer.h"
#include "server/core/session_persistence.h"
#include "server/core/session_store.h"
#include "server/grpc/mambabev_service.h"
#include "server/grpc/tenant_auth.h"
#include "server/grpc/transport_security.h"
#include "server/grpc/watch_hub.h"

namespace mambabev::server {

struct ServerOptions {
  // host:port to listen on; port 0 picks a free port (see port()).
  std::string listen_address = "0.0.0.0:50051";
  // Largest request accepted, bytes (gRPC's default of 4 MiB is too small for six raw images).
  // Must be positive.
  int max_receive_message_bytes = 64 << 20;
  // ---- Transport memory (docs/operations.md, "Memory bound") ----
  // HTTP/2 receive window of each stream, bytes: what a client may send ahead of the service's
  // reads. BDP probing is off, so the window never grows past it; a message larger than the
  // window still arrives while its stream reads. Must be positive.
  int stream_window_bytes = 2 << 20;
  // Streams one connection may have open at once (HTTP/2 SETTINGS_MAX_CONCURRENT_STREAMS); a
  // client's further streams wait in its library. Must be positive.
  int max_streams_per_connection = 32;
  // gRPC's ResourceQuota for the server: the bytes its transport may hold (received, not yet
  // parsed data, read buffers). Under pressure gRPC shrinks windows, then closes connections.
  // Must be positive.
  int64_t transport_memory_bytes = int64_t{1} << 30;
  // Serve grpc.reflection.v1alpha (for grpcurl and friends).
  bool reflection = false;
  // TLS on the listening port (transport_security.h); all empty: plaintext.
  TlsFiles tls;
  // Bearer tokens mapped to tenants (tenant_auth.h); empty: open, tenant from metadata.
  std::string auth_tokens_file;
  // See the file comment. Must be positive.
  int64_t housekeeping_interval_ms = 200;
  // AttachModel runs one batch of max_batch_size blank frames through the model first, so the
  // first client frame does not pay for allocation and the memory bound's base includes the
  // forward pass's working memory (docs/operations.md, "Memory bound").
  bool warmup = false;
  // The live viewer's share of the memory bound (server/viewer: ViewerMessageBytesBound, and its
  // max_pending_results results, each bounded as a written result is). 0 / 0: no viewer.
  int64_t viewer_message_bytes = 0;
  int viewer_pending_results = 0;
  // After the drain, how long open streams may take to write their last results and status
  // before grpc::Server::Shutdown cancels them, milliseconds. Must be positive.
  int64_t result_flush_ms = 2000;
  ServiceOptions service;
  BatcherOptions batcher;
  // bev_elements is set from the model by AttachModel.
  SessionStoreOptions sessions;
  // The session state tier (session_persistence.h): off without a backend. model_fingerprint,
  // cells, embed_dims and ttl_ms (the sessions' idle TTL) are set by AttachModel.
  SessionPersistenceOptions state_tier;
  // camera_names, max_detections and the head flags are set from the model by AttachModel when
  // camera_names is empty (nuScenes names for a six-camera model).
  FrameValidatorOptions validator;
};

class MambaBevServer {
 public:
  // INVALID_ARGUMENT for an invalid option; NOT_FOUND for an unreadable TLS or tokens file;
  // UNAVAILABLE when the address cannot be bound.
  // `observer` (metrics) and `clock` must outlive the server.
  static absl::StatusOr<std::unique_ptr<MambaBevServer>> Start(
      const ServerOptions& options, ServerObserver* observer = NoOpObserver(),
      Clock* clock = RealClock());
  ~MambaBevServer();
  MambaBevServer(const MambaBevServer&) = delete;
  MambaBevServer& operator=(const MambaBevServer&) = delete;

  // Serves `model` of `config` (weights named by `weights_identity`, see ModelInfo). Once.
  // Reports the memory bound (MemoryBound, taking the process's resident memory now as its
  // base) to the observer. INVALID_ARGUMENT when an option does not fit the model.
  absl::Status AttachModel(std::unique_ptr<InferenceModel> model, const ModelConfig& config,
                           const std::string& weights_identity);

  // See the file comment. Returns whether every accepted frame finished normally.
  bool Shutdown(absl::Time deadline);

  int port() const { return port_; }
  // Zero before AttachModel.
  MemoryBound memory_bound() const;
  // null before AttachModel.
  SessionStore* sessions() const { return sessions_.get(); }
  Batcher* batcher() const { return batcher_.get(); }
  const v1::ModelInfo* model_info() const;

 private:
  MambaBevServer(const ServerOptions& options, ServerObserver* observer, Clock* clock,
                 TenantAuthenticator auth);
  void SetServing(bool serving);
  MemoryBound ComputeMemoryBound(const ModelConfig& config, const PreprocessorOptions& images,
                                 int64_t state_bytes_cap) const;
  void Housekeeping();

  const ServerOptions options_;
  Clock* const clock_;
  WatchHub hub_;
  MambaBevService service_;
  std::unique_ptr<SessionStore> sessions_;
  std::unique_ptr<SessionPersistence> persistence_;  // null: no state tier
  std::unique_ptr<Batcher> batcher_;
  ServiceCore core_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  mutable absl::Mutex mu_;
  bool attached_ ABSL_GUARDED_BY(mu_) = false;
  MemoryBound memory_bound_ ABSL_GUARDED_BY(mu_);
  bool shut_down_ ABSL_GUARDED_BY(mu_) = false;
  absl::Notification stop_housekeeping_;
  std::thread housekeeping_;
};

}  // namespace mambabev::server
