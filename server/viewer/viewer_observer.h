// The live viewer's place in the observer chain (server/core/server_observer.h): passes every
// event on to the next observer (metrics) and hands successful results and session ends to the
// viewer. Sits between the watch hub and the metrics: MambaBevServer's observer.
//
// Threading: as ServerObserver; FoxgloveViewer::Publish and EndSession never block.
#pragma once

#include <string>

#include "server/core/server_observer.h"
#include "server/viewer/foxglove_viewer.h"

namespace mambabev::server {

class ViewerObserver final : public ServerObserver {
 public:
  // Neither is owned; both must outlive the observer.
  ViewerObserver(FoxgloveViewer* viewer, ServerObserver* next) : viewer_(viewer), next_(next) {}

  void OnFrameResult(const std::string& tenant, const FrameResult& result) override {
    next_->OnFrameResult(tenant, result);
    viewer_->Publish(tenant, result);
  }
  // A scene restart keeps the session (and its channel).
  void OnSessionEnded(const std::string& tenant, const std::string& session_id,
                      SessionEndReason reason) override {
    next_->OnSessionEnded(tenant, session_id, reason);
    if (reason != SessionEndReason::kSceneRestart) viewer_->EndSession(tenant, session_id);
  }

  void OnRejected(RejectReason r) override { next_->OnRejected(r); }
  void OnQueueDepth(int n) override { next_->OnQueueDepth(n); }
  void OnFramesInFlight(int n) override { next_->OnFramesInFlight(n); }
  void OnPreprocessed(const absl::Status& s, int64_t us) override { next_->OnPreprocessed(s, us); }
  void OnBatch(int size, int64_t us) override { next_->OnBatch(size, us); }
  void OnFrameFinished(const absl::Status& s, const StageTimings& t) override {
    next_->OnFrameFinished(s, t);
  }
  void OnModelFailure(const absl::Status& s, bool broken) override {
    next_->OnModelFailure(s, broken);
  }
  void OnSessionStarted() override { next_->OnSessionStarted(); }
  void OnHistoryReset(HistoryResetReason r) override { next_->OnHistoryReset(r); }
  void OnSessionCount(int n, int64_t bytes) override { next_->OnSessionCount(n, bytes); }
  void OnResultWritten(int64_t us) override { next_->OnResultWritten(us); }
  void OnStreamCount(int n) override { next_->OnStreamCount(n); }
  void OnUnauthenticated() override { next_->OnUnauthenticated(); }
  void OnServing(bool serving) override { next_->OnServing(serving); }
  void OnFrameBytesHeld(int64_t bytes) override { next_->OnFrameBytesHeld(bytes); }
  void OnMemoryBound(const MemoryBound& b) override { next_->OnMemoryBound(b); }
  void OnSessionCapacity(int n) override { next_->OnSessionCapacity(n); }

 private:
  FoxgloveViewer* const viewer_;
  ServerObserver* const next_;
};

}  // namespace mambabev::server
