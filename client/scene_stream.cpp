#include "client/scene_stream.h"

#include <chrono>
#include <utility>

namespace mambabev::client {

SceneStream::SceneStream(MambaBevClient* client, std::string session_id, bool mark_restarts)
    : session_id_(std::move(session_id)),
      mark_restarts_(mark_restarts),
      window_(client->options().stream_window_frames),
      max_message_bytes_(client->options().max_message_bytes) {
  context_.set_deadline(std::chrono::system_clock::now() +
                        std::chrono::milliseconds(client->options().stream_timeout_ms));
  AddCallMetadata(client->options(), session_id_, &context_);
  stream_ = client->stub()->StreamScene(&context_);
}

SceneStream::~SceneStream() {
  if (!finished_) {
    context_.TryCancel();
    stream_->Finish();
  }
}

bool SceneStream::Send(v1::Frame frame) {
  {
    absl::MutexLock lock(&mu_);
    while (!reads_done_ && unanswered_ >= window_) {
      if (reading_) {
        mu_.Await(absl::Condition(this, &SceneStream::WindowOpenOrNoReadInProgress));
      } else {
        ReadOneLocked();
      }
    }
    if (reads_done_) return false;  // the call has ended: no frame can be answered any more
    ++unanswered_;
  }
  frame.set_session_id(session_id_);
  if (restart_pending_.exchange(false)) frame.set_start_of_scene(true);
  return stream_->Write(frame);
}

bool SceneStream::CloseSend() { return stream_->WritesDone(); }

bool SceneStream::Read(v1::FrameResult* result) {
  absl::MutexLock lock(&mu_);
  while (!reads_done_ && received_.empty()) {
    if (reading_) {
      mu_.Await(absl::Condition(this, &SceneStream::ResultOrNoReadInProgress));
    } else {
      ReadOneLocked();
    }
  }
  if (received_.empty()) return false;
  *result = std::move(received_.front());
  received_.pop_front();
  return true;
}

void SceneStream::ReadOneLocked() {
  reading_ = true;
  mu_.Unlock();
  v1::FrameResult result;
  const bool ok = stream_->Read(&result);
  // Marked as soon as it arrives, so that a Send which received it restarts the scene at once.
  if (ok && mark_restarts_ &&
      result.status().code() == static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION)) {
    restart_pending_.store(true);
  }
  mu_.Lock();
  reading_ = false;
  if (ok) {
    --unanswered_;
    received_.push_back(std::move(result));
  } else {
    reads_done_ = true;
  }
}

absl::Status SceneStream::Finish() {
  finished_ = true;
  const grpc::Status status = stream_->Finish();
  if (status.error_code() == grpc::StatusCode::RESOURCE_EXHAUSTED) {
    retry_delay_ms_ = RetryDelayHintMs(context_);
    if (!retry_delay_ms_.has_value()) return MessageTooLargeError(status, max_message_bytes_);
  }
  return FromGrpcStatus(status);
}

}  // namespace mambabev::client
