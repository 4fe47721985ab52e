// The live viewer's place in the observer chain (server/core/server_observer.h): passes every
// event on to the next observer (metrics) and hands admitted frames, successful results and
// session ends to the viewer. Sits between the watch hub and the metrics: MambaBevServer's observer.
//
// Threading: as ServerObserver; FoxgloveViewer's PublishAdmitted, Publish and EndSession never
// block.
#pragma once

#include <string>

#include "server/core/server_observer.h"
#include "server/viewer/foxglove_viewer.h"

namespace mambabev::server {

class ViewerObserver final : public ForwardingObserver {
 public:
  // Neither is owned; both must outlive the observer.
  ViewerObserver(FoxgloveViewer* viewer, ServerObserver* next)
      : ForwardingObserver(next), viewer_(viewer) {}

  void OnFrameAdmitted(const FrameRequest& frame) override {
    ForwardingObserver::OnFrameAdmitted(frame);
    viewer_->PublishAdmitted(frame);
  }
  void OnFrameResult(const std::string& tenant, const FrameResult& result) override {
    ForwardingObserver::OnFrameResult(tenant, result);
    viewer_->Publish(tenant, result);
  }
  // A scene restart keeps the session (and its channel).
  void OnSessionEnded(const std::string& tenant, const std::string& session_id,
                      SessionEndReason reason) override {
    ForwardingObserver::OnSessionEnded(tenant, session_id, reason);
    if (reason != SessionEndReason::kSceneRestart) viewer_->EndSession(tenant, session_id);
  }

 private:
  FoxgloveViewer* const viewer_;
};

}  // namespace mambabev::server
