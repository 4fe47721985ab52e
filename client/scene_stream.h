// One StreamScene call: send a scene's frames, read one result per frame, in order.
//
// Pipelining: Send() and Read() may run on two threads (one writer, one reader); the server keeps a
// few frames of the stream in flight and stops reading beyond that, so Send() then blocks in gRPC
// flow control. A per-frame error arrives as a result whose status is not OK; the stream goes on.
//
// "Session unknown" policy (see mambabev_client.h): a result with status FAILED_PRECONDITION marks
// the session, and the next frame sent goes out with start_of_scene = true.
//
// Stream-level RESOURCE_EXHAUSTED (see mambabev_client.h) comes in two kinds, which Finish tells
// apart: with the server's `retry-delay-ms` trailing metadata the stream was refused by the
// server's stream limit (nothing was changed; retry_delay_ms() is set: open a new stream after it,
// a bounded number of times); without it gRPC ended the call because a frame was larger than the
// server's --max_message_bytes (or this client's max_message_bytes): Finish returns
// MessageTooLargeError and retry_delay_ms() is empty: do not resend that frame.
//
// Threading: Send/CloseSend from one thread, Read from one (possibly other) thread; Finish once,
// after Read returned false.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>

#include <grpcpp/client_context.h>
#include <grpcpp/support/sync_stream.h>

#include "absl/status/status.h"
#include "client/mambabev_client.h"

namespace mambabev::client {

class SceneStream {
 public:
  // Starts the call (x-session-id metadata, ClientOptions::stream_timeout_ms deadline).
  // `client` must outlive the stream.
  SceneStream(MambaBevClient* client, std::string session_id);
  ~SceneStream();  // cancels the call if Finish was not reached
  SceneStream(const SceneStream&) = delete;
  SceneStream& operator=(const SceneStream&) = delete;

  // Sets the frame's session_id (and start_of_scene when a restart is pending) and writes it.
  // false: the stream is broken; read the rest and Finish for the status.
  bool Send(v1::Frame frame);
  // No more frames (half-close).
  bool CloseSend();
  // Blocks for the next result. false: the stream has ended; call Finish.
  bool Read(v1::FrameResult* result);
  // The stream's final status: the same code and message as the server's, except a
  // RESOURCE_EXHAUSTED without a retry hint, which becomes MessageTooLargeError.
  absl::Status Finish();
  // After Finish returned RESOURCE_EXHAUSTED: the server's retry hint (ms) when the stream may be
  // opened again (the server's stream limit); empty otherwise (and for every other status).
  std::optional<int64_t> retry_delay_ms() const { return retry_delay_ms_; }
  // Ends the call early; pending Send/Read return false.
  void Cancel() { context_.TryCancel(); }

  bool restart_pending() const { return restart_pending_.load(); }
  const std::string& session_id() const { return session_id_; }

 private:
  std::string session_id_;
  grpc::ClientContext context_;
  std::unique_ptr<grpc::ClientReaderWriter<v1::Frame, v1::FrameResult>> stream_;
  std::atomic<bool> restart_pending_{false};
  bool finished_ = false;
  int max_message_bytes_;
  std::optional<int64_t> retry_delay_ms_;
};

}  // namespace mambabev::client
