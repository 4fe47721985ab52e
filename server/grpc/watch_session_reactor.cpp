#include "server/grpc/watch_session_reactor.h"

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
  if (!error.has_value()) {
    // Tells the subscriber it is registered; sent before any write can start.
    StartSendInitialMetadata();
    if (!hub_->Register(key_, this)) {
      error = grpc::Status(grpc::StatusCode::UNAVAILABLE, "the server is shutting down");
    }
  }
  if (error.has_value()) {
    {
      absl::MutexLock lock(&mu_);
      end_status_ = *error;
    }
    Pump();
  }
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
  enum class Action { kNone, kWrite, kFinish } action = Action::kNone;
  grpc::Status finish_status;
  {
    absl::MutexLock lock(&mu_);
    if (writing_ || finished_) return;
    if (cancelled_) {
      finished_ = true;
      finish_status = grpc::Status::CANCELLED;
      action = Action::kFinish;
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
  if (action == Action::kWrite) {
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
