// The live viewer: live sessions over the Foxglove WebSocket protocol (subprotocol
// "foxglove.websocket.v1", JSON message encoding, Foxglove's schemas; foxglove/scene_messages.h),
// which Foxglove Studio, Lichtblick and the built-in page (GET / on the same port,
// server/viewer/web/index.html) speak. Over Boost.Beast.
//
// Per live session, under "/sessions/<session id>" ("/tenants/<tenant>/sessions/<session id>"
// for a non-empty tenant), these channels:
//   .../scene            foxglove.SceneUpdate: advertised at the session's first result or
//                        admitted frame seen while a viewer is connected. A subscriber gets the
//                        session's latest result at once, then one message per result (its
//                        receive time: the frame's timestamp), in frame order; the ego entity's
//                        metadata adds frame_index and latency_us (the result's total_us) to
//                        foxglove/scene_messages.h's update.
//   .../tf               foxglove.FrameTransform: per admitted frame world -> ego (its ego pose),
//                        then ego -> each camera (its cam_to_ego), at the frame's timestamp.
//   .../<camera>/image   foxglove.CompressedImage per JPEG or PNG camera: the bytes as they
//                        arrived (no decode or encode), per admitted frame.
// The tf and camera channels are advertised at the session's first admitted frame seen while a
// viewer is connected, and serve frames admitted after a subscription. Every channel of a session
// is unadvertised when it ends. Viewers only read: subscribe and unsubscribe are the client
// operations served; every other one is answered with an error status and changes nothing.
//
// Security: with tokens (the gRPC server's --auth_tokens_file, tenant_auth.h) the upgrade request
// must carry a known token, as "?token=<token>" or "Authorization: Bearer <token>" (else HTTP
// 401), and the viewer sees its tenant's sessions only; open, it sees every session. Past
// max_viewers connected viewers an upgrade is answered 503; past 64 connections not yet answered
// or upgraded (each has 10 s to send its request), a new one is closed at once. Each viewer has a
// bounded queue: a result that finds it full is skipped for that viewer (counted); a viewer whose
// queue of advertisements also overflows is disconnected.
//
// Threading: one io thread of the viewer's own runs every connection. Publish and EndSession
// are called by the server core (the inference worker, possibly under the batcher's lock; the
// reaper): they never block and never call back into the core. With no viewer connected,
// Publish keeps nothing; results handed over and not yet fanned out are bounded by
// max_pending_results (beyond: skipped, counted). PublishAdmitted (the batcher's admitting
// thread, under its lock) copies poses and only the cameras some viewer subscribes to, and
// nothing at all for a session whose tf and camera channels nobody subscribes to (once a session
// is advertised, a lookup under a mutex of the viewer's own); frames handed over and not yet fanned
// out are bounded by max_pending_frames. Stop (or the destructor) joins the io thread.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <thread>

#include <prometheus/registry.h>

#include "absl/status/statusor.h"
#include "server/core/frame.h"

namespace mambabev::server {

struct ViewerOptions {
  // HOST:PORT; port 0 picks a free port (see port()).
  std::string listen_address;
  // Connected viewers at most; more upgrades are answered 503. Must be positive.
  int max_viewers = 16;
  // Messages queued for one viewer, not yet written; a result finding the queue full is skipped
  // for that viewer. Must be positive.
  int max_queued_messages = 16;
  // Bytes of the message data queued for one viewer, not yet written (scene JSON, base64 images);
  // a message that would pass it is skipped for that viewer (counted), so no message larger than
  // it is ever sent. Must be positive.
  int64_t max_queued_bytes = int64_t{16} << 20;
  // Results handed over by Publish and not yet fanned out; beyond, a result is skipped for every
  // viewer. Must be positive.
  int max_pending_results = 64;
  // Admitted frames (poses and the subscribed cameras' bytes) handed over by PublishAdmitted and
  // not yet fanned out; beyond, a frame is skipped for every viewer. Must be positive.
  int max_pending_frames = 8;
  // Camera bytes those pending frames hold at most; a frame whose subscribed cameras would pass
  // it is skipped. Must be positive.
  int64_t max_pending_frame_bytes = int64_t{32} << 20;
  // Tokens file (tenant_auth.h); empty: open.
  std::string auth_tokens_file;
  // serverInfo's name.
  std::string server_name = "mambabev-server";
};

// The most bytes the viewer holds for messages: every viewer's queued message data and the
// pending frames' camera bytes. With max_pending_results results (the server bounds each) it is
// the viewer's term of the server's memory bound (docs/operations.md, "Memory bound").
int64_t ViewerMessageBytesBound(const ViewerOptions& options);

class FoxgloveViewer {
 public:
  // Listens and starts the io thread. INVALID_ARGUMENT for a bad address or option, or the
  // tokens file's error; UNAVAILABLE when the address cannot be bound. The metrics
  // (mambabev_viewer_*) are added to `registry` (not owned; must outlive the viewer).
  static absl::StatusOr<std::unique_ptr<FoxgloveViewer>> Start(const ViewerOptions& options,
                                                               prometheus::Registry* registry);
  ~FoxgloveViewer();

  // A successful result of `tenant`'s session (the ServerObserver's OnFrameResult).
  void Publish(const std::string& tenant, const FrameResult& result);
  // A frame the batcher admitted (the ServerObserver's OnFrameAdmitted), for its session's tf and
  // camera channels.
  void PublishAdmitted(const FrameRequest& frame);
  // The session ended: its channels are unadvertised.
  void EndSession(const std::string& tenant, const std::string& session_id);
  // Closes every connection and the listener, then joins the io thread. Idempotent.
  void Stop();

  int port() const;
  // Counter values, as exported.
  int64_t skipped_messages() const;
  int64_t refused_upgrades(const std::string& reason) const;
  // Camera bytes PublishAdmitted copied for subscribers.
  int64_t image_bytes_copied() const;

  class Impl;

 private:
  explicit FoxgloveViewer(std::unique_ptr<Impl> impl);

  std::unique_ptr<Impl> impl_;
};

}  // namespace mambabev::server
