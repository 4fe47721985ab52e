#include "client/scene_stream.h"

#include <chrono>
#include <utility>

namespace mambabev::client {

SceneStream::SceneStream(MambaBevClient* client, std::string session_id)
    : session_id_(std::move(session_id)), max_message_bytes_(client->options().max_message_bytes) {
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
  frame.set_session_id(session_id_);
  if (restart_pending_.exchange(false)) frame.set_start_of_scene(true);
  return stream_->Write(frame);
}

bool SceneStream::CloseSend() { return stream_->WritesDone(); }

bool SceneStream::Read(v1::FrameResult* result) {
  if (!stream_->Read(result)) return false;
  if (result->status().code() == static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION)) {
    restart_pending_.store(true);
  }
  return true;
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
