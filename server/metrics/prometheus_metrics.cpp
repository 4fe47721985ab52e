#include "server/metrics/prometheus_metrics.h"

#include <utility>

#include "absl/strings/str_cat.h"

namespace mambabev::server {
namespace {

using prometheus::Histogram;

// Seconds, from 1 ms (a small model's stage) to a minute (a stalled worker).
const Histogram::BucketBoundaries& LatencyBuckets() {
  static const Histogram::BucketBoundaries kBuckets = {
      0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60};
  return kBuckets;
}

double Seconds(int64_t us) { return static_cast<double>(us) * 1e-6; }

prometheus::Family<Histogram>& StageFamily(prometheus::Registry& registry) {
  return prometheus::BuildHistogram()
      .Name("mambabev_stage_latency_seconds")
      .Help("Time a successful frame spent in each stage: queue (waiting for a batch), "
            "preprocess (image decode and normalise), inference (its batch's forward pass), "
            "write (result ready to on the wire, StreamScene)")
      .Register(registry);
}

}  // namespace

PrometheusMetrics::PrometheusMetrics()
    : registry_(std::make_shared<prometheus::Registry>()),
      rejected_(prometheus::BuildCounter()
                    .Name("mambabev_frames_rejected_total")
                    .Help("Frames refused before they were accepted, by reason")
                    .Register(*registry_)),
      frame_latency_(prometheus::BuildHistogram()
                         .Name("mambabev_frame_latency_seconds")
                         .Help("Admission to result ready, successful frames")
                         .Register(*registry_)
                         .Add({}, LatencyBuckets())),
      stage_latency_(StageFamily(*registry_)),
      queue_latency_(stage_latency_.Add({{"stage", "queue"}}, LatencyBuckets())),
      preprocess_latency_(stage_latency_.Add({{"stage", "preprocess"}}, LatencyBuckets())),
      inference_latency_(stage_latency_.Add({{"stage", "inference"}}, LatencyBuckets())),
      write_latency_(stage_latency_.Add({{"stage", "write"}}, LatencyBuckets())),
      batch_size_(prometheus::BuildHistogram()
                      .Name("mambabev_batch_size")
                      .Help("Frames per model call")
                      .Register(*registry_)
                      .Add({}, Histogram::BucketBoundaries{1, 2, 3, 4, 6, 8, 12, 16, 24, 32})),
      queue_depth_(prometheus::BuildGauge()
                       .Name("mambabev_queue_depth")
                       .Help("Frames admitted and not yet taken into a batch")
                       .Register(*registry_)
                       .Add({})),
      frames_in_flight_(prometheus::BuildGauge()
                            .Name("mambabev_frames_in_flight")
                            .Help("Frames admitted and not yet finished")
                            .Register(*registry_)
                            .Add({})),
      sessions_active_(prometheus::BuildGauge()
                           .Name("mambabev_sessions_active")
                           .Help("Live sessions")
                           .Register(*registry_)
                           .Add({})),
      session_state_bytes_(prometheus::BuildGauge()
                               .Name("mambabev_session_state_bytes")
                               .Help("Bytes of temporal state charged for the live sessions")
                               .Register(*registry_)
                               .Add({})),
      sessions_started_(prometheus::BuildCounter()
                            .Name("mambabev_sessions_started_total")
                            .Help("Sessions created")
                            .Register(*registry_)
                            .Add({})),
      sessions_ended_(prometheus::BuildCounter()
                          .Name("mambabev_sessions_ended_total")
                          .Help("Sessions ended (scene_restart: a scene ended, its session lives "
                                "on), by reason")
                          .Register(*registry_)),
      history_resets_(prometheus::BuildCounter()
                          .Name("mambabev_history_resets_total")
                          .Help("Frames run without their session's previous BEV map, by reason")
                          .Register(*registry_)),
      state_loads_(prometheus::BuildCounter()
                       .Name("mambabev_session_state_loads_total")
                       .Help("Lookups of unknown sessions in the session state tier, by outcome")
                       .Register(*registry_)),
      state_saves_(prometheus::BuildCounter()
                       .Name("mambabev_session_state_saves_total")
                       .Help("Session snapshots meant for the session state tier, by outcome")
                       .Register(*registry_)),
      worker_failures_(prometheus::BuildCounter()
                           .Name("mambabev_worker_failures_total")
                           .Help("Failed model calls (each fails its batch's frames)")
                           .Register(*registry_)
                           .Add({})),
      worker_healthy_(prometheus::BuildGauge()
                          .Name("mambabev_worker_healthy")
                          .Help("1 while the inference worker runs frames, 0 once it failed")
                          .Register(*registry_)
                          .Add({})),
      serving_(prometheus::BuildGauge()
                   .Name("mambabev_serving")
                   .Help("1 while grpc.health.v1 reports SERVING")
                   .Register(*registry_)
                   .Add({})),
      streams_active_(prometheus::BuildGauge()
                          .Name("mambabev_streams_active")
                          .Help("Open StreamScene calls")
                          .Register(*registry_)
                          .Add({})),
      frame_bytes_held_(prometheus::BuildGauge()
                            .Name("mambabev_frame_bytes_held")
                            .Help("Encoded image bytes of frames read and not yet decoded")
                            .Register(*registry_)
                            .Add({})),
      memory_bound_(prometheus::BuildGauge()
                        .Name("mambabev_memory_bound_bytes")
                        .Help("Worst-case resident memory as the limits set it, by part "
                              "(docs/operations.md, Memory bound)")
                        .Register(*registry_)),
      session_capacity_(prometheus::BuildGauge()
                            .Name("mambabev_session_capacity")
                            .Help("Most live sessions: min(--max_sessions, --max_state_bytes / "
                                  "state bytes per session)")
                            .Register(*registry_)
                            .Add({})),
      unauthenticated_(prometheus::BuildCounter()
                           .Name("mambabev_unauthenticated_calls_total")
                           .Help("Calls refused for a missing or invalid bearer token")
                           .Register(*registry_)
                           .Add({})),
      model_info_(prometheus::BuildGauge()
                      .Name("mambabev_model_info")
                      .Help("The served model, as labels (value 1)")
                      .Register(*registry_)) {
  auto& frames = prometheus::BuildCounter()
                     .Name("mambabev_frames_total")
                     .Help("Frames answered, accepted or refused, by final gRPC status code")
                     .Register(*registry_);
  for (int code = 0; code < kStatusCodes; ++code) {
    frames_by_code_[code] = &frames.Add(
        {{"code", absl::StatusCodeToString(static_cast<absl::StatusCode>(code))}});
  }
  for (RejectReason reason :
       {RejectReason::kInvalidFrame, RejectReason::kMissingHead, RejectReason::kUnknownSession, RejectReason::kStaleTimestamp,
        RejectReason::kQueueFull, RejectReason::kSessionQueueFull, RejectReason::kSessionsFull,
        RejectReason::kTenantSessionsFull, RejectReason::kTenantQueueFull,
        RejectReason::kRateLimited, RejectReason::kFrameBytesFull, RejectReason::kUnavailable}) {
    rejected_.Add({{"reason", ToString(reason)}});
  }
  for (SessionEndReason reason :
       {SessionEndReason::kEndedByClient, SessionEndReason::kIdleTtl,
        SessionEndReason::kLruEviction, SessionEndReason::kSceneRestart}) {
    sessions_ended_.Add({{"reason", ToString(reason)}});
  }
  for (HistoryResetReason reason : {HistoryResetReason::kStartOfScene, HistoryResetReason::kTimeGap,
                                    HistoryResetReason::kEgoJump}) {
    history_resets_.Add({{"reason", ToString(reason)}});
  }
  for (StateLoadOutcome outcome :
       {StateLoadOutcome::kRestored, StateLoadOutcome::kMissing, StateLoadOutcome::kCorrupt,
        StateLoadOutcome::kOtherModel, StateLoadOutcome::kWrongSize, StateLoadOutcome::kOtherSession,
        StateLoadOutcome::kNoRoom, StateLoadOutcome::kFailed}) {
    state_loads_.Add({{"outcome", ToString(outcome)}});
  }
  for (StateSaveOutcome outcome : {StateSaveOutcome::kSaved, StateSaveOutcome::kFailed,
                                   StateSaveOutcome::kDropped, StateSaveOutcome::kUnsaved}) {
    state_saves_.Add({{"outcome", ToString(outcome)}});
  }
  worker_healthy_.Set(1);
}

void PrometheusMetrics::SetModelInfo(const ModelLabels& labels) {
  model_info_
      .Add({{"preset", labels.preset}, {"weights", labels.weights}, {"device", labels.device}})
      .Set(1);
}

void PrometheusMetrics::OnRejected(RejectReason reason) {
  rejected_.Add({{"reason", ToString(reason)}}).Increment();
  frames_by_code_[static_cast<int>(StatusCodeOf(reason))]->Increment();
}

void PrometheusMetrics::OnQueueDepth(int queued_frames) { queue_depth_.Set(queued_frames); }

void PrometheusMetrics::OnFramesInFlight(int frames) { frames_in_flight_.Set(frames); }

void PrometheusMetrics::OnBatch(int batch_size, int64_t /*inference_us*/) {
  batch_size_.Observe(batch_size);
}

void PrometheusMetrics::OnFrameFinished(const absl::Status& status, const StageTimings& timings) {
  const int code = static_cast<int>(status.code());
  frames_by_code_[code >= 0 && code < kStatusCodes ? code : 2]->Increment();  // 2: UNKNOWN
  if (!status.ok()) return;
  frame_latency_.Observe(Seconds(timings.total_us));
  queue_latency_.Observe(Seconds(timings.queue_us));
  preprocess_latency_.Observe(Seconds(timings.preprocess_us));
  inference_latency_.Observe(Seconds(timings.inference_us));
}

void PrometheusMetrics::OnModelFailure(const absl::Status& /*status*/, bool worker_broken) {
  worker_failures_.Increment();
  if (worker_broken) worker_healthy_.Set(0);
}

void PrometheusMetrics::OnSessionStarted() { sessions_started_.Increment(); }

void PrometheusMetrics::OnSessionEnded(const std::string& /*tenant*/,
                                       const std::string& /*session_id*/,
                                       SessionEndReason reason) {
  sessions_ended_.Add({{"reason", ToString(reason)}}).Increment();
}

void PrometheusMetrics::OnSessionStateLoad(StateLoadOutcome outcome) {
  state_loads_.Add({{"outcome", ToString(outcome)}}).Increment();
}

void PrometheusMetrics::OnSessionStateSave(StateSaveOutcome outcome, int snapshots) {
  state_saves_.Add({{"outcome", ToString(outcome)}}).Increment(snapshots);
}

void PrometheusMetrics::OnHistoryReset(HistoryResetReason reason) {
  history_resets_.Add({{"reason", ToString(reason)}}).Increment();
}

void PrometheusMetrics::OnSessionCount(int sessions, int64_t state_bytes) {
  sessions_active_.Set(sessions);
  session_state_bytes_.Set(static_cast<double>(state_bytes));
}

void PrometheusMetrics::OnResultWritten(int64_t write_us) { write_latency_.Observe(Seconds(write_us)); }

void PrometheusMetrics::OnStreamCount(int streams) { streams_active_.Set(streams); }

void PrometheusMetrics::OnUnauthenticated() { unauthenticated_.Increment(); }

void PrometheusMetrics::OnServing(bool serving) {
  serving_.Set(serving ? 1 : 0);
  serving_now_.store(serving, std::memory_order_release);
}

void PrometheusMetrics::OnFrameBytesHeld(int64_t bytes) {
  frame_bytes_held_.Set(static_cast<double>(bytes));
}

void PrometheusMetrics::OnMemoryBound(const MemoryBound& bound) {
  const std::pair<const char*, int64_t> parts[] = {
      {"base", bound.base_bytes},           {"session_state", bound.session_state_bytes},
      {"frames", bound.frame_bytes},        {"transport", bound.transport_bytes},
      {"results", bound.result_bytes},      {"viewer", bound.viewer_bytes},
      {"total", bound.total_bytes()}};
  for (const auto& [part, bytes] : parts) {
    memory_bound_.Add({{"part", part}}).Set(static_cast<double>(bytes));
  }
}

void PrometheusMetrics::OnSessionCapacity(int sessions) { session_capacity_.Set(sessions); }

}  // namespace mambabev::server
