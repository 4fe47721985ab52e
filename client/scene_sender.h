// A whole scene over StreamScene calls that survives a broken stream: SceneSender opens a
// SceneStream, and when the stream breaks (the replica died, a proxy reset the stream, the server
// drained) it opens another and resends the frames that have no result yet.
//
// Contract: every frame the source gives (FrameSource) gets exactly one final result
// (ResultSink), in frame order: OK, or an error this client reports. None is dropped, none is
// reported twice.
//
// Recovery rules (docs/clients.md "Recovery"):
// - A stream that ends with a broken-stream status (IsBrokenStream: UNAVAILABLE; UNKNOWN or
//   INTERNAL from a reset HTTP/2 stream or one that ended without the server's status, as a
//   proxy reports a dead backend; CANCELLED, which this client never asks for;
//   RESOURCE_EXHAUSTED with the server's retry hint) is opened again after
//   RetryBackoffMs(ClientOptions::stream_retry, ...), with the hint as a floor. Before each
//   stream the channel must connect within ClientOptions::connect_timeout_ms, or the attempt
//   fails UNAVAILABLE (a refused or unreachable proxy never hangs the scene).
// - A per-frame result FAILED_PRECONDITION (the replica does not know the session: it moved) or
//   UNAVAILABLE (the replica shut down or its worker failed before the frame ran) is not final:
//   the frame never ran. The stream is half-closed, and the next one resends the frame, with
//   start_of_scene = true after FAILED_PRECONDITION ("session unknown" policy,
//   mambabev_client.h). Frames sent behind it on the old stream are answered and kept, or resent
//   (if one behind it ran, the resent frame is OUT_OF_RANGE, below).
// - A resent frame that the replica had in fact already run (its result was lost with the
//   stream) is answered OUT_OF_RANGE (timestamp not after the session's last): that is its final
//   result, reported as an error, not resent.
// - Every other status is final: a per-frame error is that frame's result; a stream that ends
//   with any other status (or after stream_retry.max_attempts calls in a row that produced no OK
//   result) ends the scene: every frame without a result gets one with that status, and the
//   source is asked for no more frames.
//
// Threading: Run blocks. It calls the FrameSource on a thread of its own, the ResultSink on the
// calling thread; the two may wait on each other (a closed loop: frame i + 1 after result i).
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "client/mambabev_client.h"

namespace mambabev::client {

// What a scene cost, for callers to report.
struct SceneCounts {
  int64_t frames = 0;   // frames the source gave (each has one final result)
  int64_t ok = 0;       // final results OK
  int64_t failed = 0;   // final results with an error
  int64_t without_history = 0;  // OK results of frames after the scene's first that ran without
                                // history (used_history false): the session restarted
  int64_t restored = 0;         // OK results that continued the session on another replica from
                                // the session state tier (restored_history)
  int64_t stream_restarts = 0;  // StreamScene calls opened after the first
  int64_t resent = 0;           // frame sends beyond each frame's first
};

// Whether a stream that ended with `status` (not OK) broke on the way and may be opened again.
// `retry_hint`: the server's retry-delay-ms hint (SceneStream::retry_delay_ms).
bool IsBrokenStream(const absl::Status& status, const std::optional<int64_t>& retry_hint);

class SceneSender {
 public:
  // The frame at `index` (0, 1, 2, ... once each), or nullopt: the scene has ended. May block to
  // pace the scene. session_id is set by the sender, start_of_scene is kept (and set on a
  // restart).
  using FrameSource = std::function<std::optional<v1::Frame>(int64_t index)>;
  // The final result of frame `index`. A result the client made (no server answered) has the
  // frame's timestamp_us and the error's code and message.
  using ResultSink = std::function<void(int64_t index, const v1::FrameResult& result)>;
  // A stream call was opened again: `attempt` (2, 3, ...) calls in a row without an OK result,
  // after `backoff_ms`, because of `why`. For a log line; may be empty.
  using RestartSink = std::function<void(int attempt, int64_t backoff_ms, const absl::Status& why)>;

  // `client` must outlive the sender.
  SceneSender(MambaBevClient* client, std::string session_id)
      : client_(client), session_id_(std::move(session_id)) {}

  // Sends the scene; returns once every frame has its result. `counts` then holds the totals.
  // The status is OK, or the error that ended the scene early (its frames without a result got
  // it too).
  absl::Status Run(const FrameSource& source, const ResultSink& sink,
                   const RestartSink& on_restart = nullptr);
  const SceneCounts& counts() const { return counts_; }

 private:
  MambaBevClient* client_;
  std::string session_id_;
  SceneCounts counts_;
};

}  // namespace mambabev::client
