#include "server/grpc/watch_hub.h"

#include <memory>

#include "server/grpc/convert.h"
#include "server/grpc/watch_session_reactor.h"

namespace mambabev::server {

bool WatchHub::Register(const SessionKey& key, WatchSessionReactor* reactor) {
  absl::MutexLock lock(&mu_);
  if (ended_) return false;
  auto latest = latest_.find(key);
  reactor->SetLive(latest == latest_.end() ? nullptr : latest->second);
  subscribers_[key].insert(reactor);
  return true;
}

void WatchHub::Unregister(const SessionKey& key, WatchSessionReactor* reactor) {
  absl::MutexLock lock(&mu_);
  auto it = subscribers_.find(key);
  if (it == subscribers_.end()) return;
  it->second.erase(reactor);
  if (it->second.empty()) subscribers_.erase(it);
}

void WatchHub::OnFrameResult(const std::string& tenant, const FrameResult& result) {
  ForwardingObserver::OnFrameResult(tenant, result);
  auto latest = std::make_shared<const FrameResult>(result);
  const SessionKey key(tenant, result.session_id);
  std::vector<WatchSessionReactor*> pinned;
  {
    absl::MutexLock lock(&mu_);
    latest_[key] = std::move(latest);
    auto it = subscribers_.find(key);
    if (it == subscribers_.end()) return;
    auto wire = std::make_shared<v1::FrameResult>();
    ResultToProto(result, wire.get());
    std::shared_ptr<const v1::FrameResult> shared = std::move(wire);
    for (WatchSessionReactor* reactor : it->second) {
      reactor->PushPinned(shared);
      pinned.push_back(reactor);
    }
  }
  PumpAndUnpin(pinned);
}

void WatchHub::OnSessionEnded(const std::string& tenant, const std::string& session_id,
                              SessionEndReason reason) {
  ForwardingObserver::OnSessionEnded(tenant, session_id, reason);
  if (reason != SessionEndReason::kSceneRestart) {
    EndSession(SessionKey(tenant, session_id), grpc::Status::OK);
  }
}

void WatchHub::EndSession(const SessionKey& key, const grpc::Status& status) {
  std::vector<WatchSessionReactor*> pinned;
  {
    absl::MutexLock lock(&mu_);
    latest_.erase(key);
    auto it = subscribers_.find(key);
    if (it == subscribers_.end()) return;
    for (WatchSessionReactor* reactor : it->second) {
      reactor->EndPinned(status);
      pinned.push_back(reactor);
    }
    subscribers_.erase(it);
  }
  PumpAndUnpin(pinned);
}

void WatchHub::EndAll(const grpc::Status& status) {
  std::vector<WatchSessionReactor*> pinned;
  {
    absl::MutexLock lock(&mu_);
    ended_ = true;
    for (auto& [key, reactors] : subscribers_) {
      for (WatchSessionReactor* reactor : reactors) {
        reactor->EndPinned(status);
        pinned.push_back(reactor);
      }
    }
    subscribers_.clear();
  }
  PumpAndUnpin(pinned);
}

void WatchHub::PumpAndUnpin(const std::vector<WatchSessionReactor*>& reactors) {
  for (WatchSessionReactor* reactor : reactors) {
    reactor->Pump();
    reactor->Unpin();
  }
}

std::vector<SessionKey> WatchHub::WatchedSessions() const {
  absl::MutexLock lock(&mu_);
  std::vector<SessionKey> keys;
  keys.reserve(subscribers_.size());
  for (const auto& entry : subscribers_) keys.push_back(entry.first);
  return keys;
}

std::vector<WatchHub::LatestResult> WatchHub::LatestResults() const {
  absl::MutexLock lock(&mu_);
  return std::vector<LatestResult>(latest_.begin(), latest_.end());
}

void WatchHub::ForgetLatest(const SessionKey& key,
                            const std::shared_ptr<const FrameResult>& result) {
  absl::MutexLock lock(&mu_);
  auto it = latest_.find(key);
  if (it != latest_.end() && it->second == result) latest_.erase(it);
}

}  // namespace mambabev::server
