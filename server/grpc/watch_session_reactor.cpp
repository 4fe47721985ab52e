#include "server/grpc/watch_session_reactor.h"

#include "server/grpc/convert.h"
#include "server/grpc/handoff_annotations.h"

#include <utility>

namespace mambabev::server {

WatchSessionReactor::WatchSessionReactor(WatchHub* hub, SessionKey key, int buffer_size,
                                         std::optional<grpc::Status> error)
    : hub_(hub), key_(std::move(key)), buffer_(buffer_size) {
  {
    // Publishes the members initialised above to the thread of any reaction gRPC may run once
    // it has this reactor (OnCancel can come as soon as the first operation starts).
    absl::MutexLock lock(&mu_);
  }
  if (!error.has_value() && !hub_->Register(key_, this)) {
    error = grpc::Status(grpc::StatusCode::UNAVAILABLE, "the server is shutting down");
  }
  if (error.has_value()) {
    absl::MutexLock lock(&mu_);
    end_status_ = *error;
  }
  Pump();  // the live event, or the end
}

void WatchSessionReactor::SetLive(std::shared_ptr<const FrameResult> latest) {
  absl::MutexLock lock(&mu_);
  live_due_ = true;
  live_latest_ = std::move(latest);
}

void WatchSessionReactor::PushPinned(std::shared_ptr<const v1::FrameResult> result) {
  absl::MutexLock lock(&mu_);
  PinLocked();
  if (!end_status_.has_value()) buffer_.Push(std::move(result));
}

void WatchSessionReactor::EndPinned(const grpc::Status& status) {
  absl::MutexLock lock(&mu_);
  PinLocked();
  if (!end_status_.has_value()) end_status_ = status;
}

void WatchSessionReactor::Pump() {
  enum class Action { kNone, kWriteLive, kWrite, kFinish } action = Action::kNone;
  grpc::Status finish_status;
  std::shared_ptr<const FrameResult> live_latest;
  {
    absl::MutexLock lock(&mu_);
    if (writing_ || finished_) return;
    if (cancelled_) {
      finished_ = true;
      finish_status = grpc::Status::CANCELLED;
      action = Action::kFinish;
    } else if (live_due_) {
      live_due_ = false;
      live_latest = std::move(live_latest_);
      writing_ = true;
      action = Action::kWriteLive;
    } else if (!buffer_.empty()) {
      auto [result, dropped] = buffer_.Pop();
      *event_.mutable_result() = *result;
      event_.set_dropped(dropped);
      writing_ = true;
      action = Action::kWrite;
    } else if (end_status_.has_value()) {
      finished_ = true;
      finish_status = *end_status_;
      action = Action::kFinish;
    }
  }
  if (action == Action::kWriteLive) {
    // event_ is the writer's from writing_ on, so it is filled outside the lock, which a hub
    // push on the worker would otherwise wait for.
    event_.Clear();
    v1::WatchLive* live = event_.mutable_live();
    if (live_latest != nullptr) ResultToProto(*live_latest, live->mutable_latest());
  }
  if (action == Action::kWriteLive || action == Action::kWrite) {
    HandOffToGrpc(&event_);
    StartWrite(&event_);
  }
  if (action == Action::kFinish) Finish(finish_status);
}

void WatchSessionReactor::OnWriteDone(bool ok) {
  TakeBackFromGrpc(&event_);
  {
    absl::MutexLock lock(&mu_);
    writing_ = false;
    if (!ok) cancelled_ = true;
  }
  Pump();
}

void WatchSessionReactor::OnCancel() {
  {
    absl::MutexLock lock(&mu_);
    cancelled_ = true;
  }
  Pump();
}

void WatchSessionReactor::OnDone() {
  hub_->Unregister(key_, this);
  Done();
}

}  // namespace mambabev::server
