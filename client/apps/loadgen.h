// Load generation against a MambaBEV server (mambabev-loadgen): N concurrent sessions, each on its
// own StreamScene call, sending scene frames (a scene directory, cycled) or synthetic frames built
// from the server's model info (client/synthetic_frame.h).
//
// Each session sends through client::SceneSender (scene_sender.h): a broken stream is reopened
// and the frames without a result resent, so every frame sent gets exactly one result.
//
// Pacing per session: fps > 0 sends frame i at start + i / fps (open loop; a frame waits while
// the stream has client.stream_window_frames frames unanswered, scene_stream.h); fps = 0 is
// closed loop: frame i + 1 goes out when the result of frame i has arrived. A session stops after `frames` frames
// (0: no limit) or once `duration_s` has passed (0: no limit), whichever comes first; at least
// one of the two must be set.
//
// Accounting (per run, the invariant frames_sent == results + sum(errors) always holds):
//   frames_sent  frames whose SceneStream::Send returned true;
//   results      results with status OK;
//   errors       code name -> count, over (a) results with a non-OK status (the per-frame code)
//                (the error SceneSender reports for frames it gave up on included) and (b) sent
//                frames that got no result, counted under the session's final status code
//                ("UNKNOWN" when it ended OK); SceneSender leaves none, so unanswered is 0;
//   without_history  OK results after a session's first frame that ran without history
//                (the session restarted on a replica that did not know it);
//   restored     OK results that continued a moved session from the server's session state
//                tier (restored_history: nothing restarted);
//   stream_restarts  StreamScene calls opened after each session's first.
// Client latency is the time from just before Send to the result's arrival, for OK results;
// the server split (queue, preprocess, inference, total) and batch sizes come from OK results.
//
// Threading: RunLoad blocks; it runs two threads per session.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/mambabev_client.h"

namespace mambabev::client {

struct LoadgenOptions {
  ClientOptions client;
  int sessions = 1;
  int frames = 10;          // per session; 0: until duration_s
  double fps = 0.0;         // per session; 0: closed loop
  double duration_s = 0.0;  // 0: until `frames`
  std::string scene_dir;    // empty: synthetic frames
  std::string session_prefix = "loadgen";  // session k is "<prefix>-<k>"
  float score_threshold = 0.0f;
};

// What one session saw: one entry per result in arrival order, and the stream's end.
struct SessionTally {
  struct Result {
    int code = 0;  // gRPC code of the result's status
    double latency_ms = 0.0;
    int batch_size = 0;
    int64_t queue_us = 0, preprocess_us = 0, inference_us = 0, total_us = 0;
  };
  int64_t sent = 0;
  std::vector<Result> results;
  absl::Status finish;  // SceneSender::Run's status
  int64_t without_history = 0;
  int64_t restored = 0;
  int64_t stream_restarts = 0;
};

struct LatencySummary {
  double p50 = 0.0, p90 = 0.0, p99 = 0.0, max = 0.0, mean = 0.0;
};

struct LoadReport {
  int sessions = 0;
  int64_t frames_sent = 0;
  int64_t results = 0;
  std::map<std::string, int64_t> errors;  // code name -> frames
  int64_t unanswered = 0;                 // the part of `errors` that had no result
  int64_t without_history = 0;
  int64_t restored = 0;
  int64_t stream_restarts = 0;
  double wall_s = 0.0;
  double throughput_fps = 0.0;  // results / wall_s
  LatencySummary latency_ms;    // client side, OK results
  // Server-side means over OK results, ms.
  double queue_ms = 0.0, preprocess_ms = 0.0, inference_ms = 0.0, server_total_ms = 0.0;
  std::map<int, int64_t> batch_sizes;  // batch size -> OK results
  double mean_batch_size = 0.0;
  std::map<std::string, int64_t> stream_status;  // final status code name -> streams

  int64_t TotalErrors() const;
  nlohmann::ordered_json ToJson() const;
  // Human-readable, several lines.
  std::string ToText() const;
};

// Nearest-rank percentile (p in (0, 100]) of `values`; 0 for none. Sorts `values`.
double Percentile(std::vector<double>& values, double p);

// The report of sessions that ran for `wall_s` seconds (the accounting above).
LoadReport Summarize(const std::vector<SessionTally>& sessions, double wall_s);

// Called from a monitor thread about 5 times a second, and once at the end: frames sent and
// results (of any status) received so far, over all sessions.
using ProgressFn = std::function<void(int64_t sent, int64_t received)>;

// Runs one load. Errors: InvalidArgument for bad options, the scene reader's error for an
// unreadable --scene, GetModelInfo's error when the server cannot be asked for synthetic frames.
absl::StatusOr<LoadReport> RunLoad(MambaBevClient* client, const LoadgenOptions& options,
                                   const ProgressFn& progress = nullptr);

}  // namespace mambabev::client
