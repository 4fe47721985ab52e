// Prometheus metrics of the serving process: a ServerObserver that records the core's and the
// transport's events into a prometheus-cpp registry (served by metrics_http_server.h).
// Components never see the registry: they report to the ServerObserver interface only.
//
// Metric names are prefixed mambabev_; docs/operations.md lists each with its meaning. Latency
// histograms observe successful frames only; frames_total counts every frame answered, accepted
// or refused, by status code. No label carries a session id or a tenant: the endpoint serves no
// session data.
//
// Threading: every method is thread-safe and short (prometheus-cpp's own per-metric locks).
#pragma once

#include <atomic>

#include <array>
#include <memory>
#include <string>

#include <prometheus/counter.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>

#include "absl/status/statusor.h"
#include "server/core/server_observer.h"

namespace mambabev::server {

// What the mambabev_model_info gauge carries as labels.
struct ModelLabels {
  std::string preset;   // "small", "base", "tiny" or "config"
  std::string weights;  // the weights identity (ModelInfo.weights_identity)
  std::string device;   // "cpu", "cuda:0", ...
};

class PrometheusMetrics final : public ServerObserver {
 public:
  PrometheusMetrics();

  // Sets mambabev_model_info{preset,weights,device} = 1 (once the model is loaded; once).
  void SetModelInfo(const ModelLabels& labels);
  const std::shared_ptr<prometheus::Registry>& registry() const { return registry_; }

  void OnRejected(RejectReason reason) override;
  void OnQueueDepth(int queued_frames) override;
  void OnFramesInFlight(int frames) override;
  void OnBatch(int batch_size, int64_t inference_us) override;
  void OnFrameFinished(const absl::Status& status, const StageTimings& timings) override;
  void OnModelFailure(const absl::Status& status, bool worker_broken) override;
  void OnSessionStarted() override;
  void OnSessionEnded(const std::string& tenant, const std::string& session_id,
                      SessionEndReason reason) override;
  void OnHistoryReset(HistoryResetReason reason) override;
  void OnSessionCount(int sessions, int64_t state_bytes) override;
  void OnSessionStateLoad(StateLoadOutcome outcome) override;
  void OnSessionStateSave(StateSaveOutcome outcome, int snapshots) override;
  void OnResultWritten(int64_t write_us) override;
  void OnStreamCount(int streams) override;
  void OnUnauthenticated() override;
  void OnServing(bool serving) override;
  // The latest OnServing value (false before the first): what /ready answers. Any thread.
  bool serving() const { return serving_now_.load(std::memory_order_acquire); }
  void OnFrameBytesHeld(int64_t bytes) override;
  void OnMemoryBound(const MemoryBound& bound) override;
  void OnSessionCapacity(int sessions) override;

 private:
  static constexpr int kStatusCodes = 17;  // absl::StatusCode 0..16

  std::shared_ptr<prometheus::Registry> registry_;
  std::array<prometheus::Counter*, kStatusCodes> frames_by_code_{};
  prometheus::Family<prometheus::Counter>& rejected_;
  prometheus::Histogram& frame_latency_;
  prometheus::Family<prometheus::Histogram>& stage_latency_;
  prometheus::Histogram& queue_latency_;
  prometheus::Histogram& preprocess_latency_;
  prometheus::Histogram& inference_latency_;
  prometheus::Histogram& write_latency_;
  prometheus::Histogram& batch_size_;
  prometheus::Gauge& queue_depth_;
  prometheus::Gauge& frames_in_flight_;
  prometheus::Gauge& sessions_active_;
  prometheus::Gauge& session_state_bytes_;
  prometheus::Counter& sessions_started_;
  prometheus::Family<prometheus::Counter>& sessions_ended_;
  prometheus::Family<prometheus::Counter>& history_resets_;
  prometheus::Family<prometheus::Counter>& state_loads_;
  prometheus::Family<prometheus::Counter>& state_saves_;
  prometheus::Counter& worker_failures_;
  prometheus::Gauge& worker_healthy_;
  prometheus::Gauge& serving_;
  std::atomic<bool> serving_now_{false};
  prometheus::Gauge& streams_active_;
  prometheus::Gauge& frame_bytes_held_;
  prometheus::Family<prometheus::Gauge>& memory_bound_;
  prometheus::Gauge& session_capacity_;
  prometheus::Counter& unauthenticated_;
  prometheus::Family<prometheus::Gauge>& model_info_;
};

}  // namespace mambabev::server
