#include "server/grpc/stream_scene_reactor.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "server/grpc/convert.h"
#include "server/grpc/frame_byte_budget.h"
#include "server/grpc/handoff_annotations.h"
#include "server/grpc/mambabev_service.h"

namespace mambabev::server {

StreamSceneReactor::StreamSceneReactor(MambaBevService* service,
                                       grpc::CallbackServerContext* context)
    : service_(service), metadata_session_id_(MetadataSessionIdOf(*context)) {
  absl::StatusOr<std::string> tenant = service_->Authenticate(*context);
  const absl::Status admitted = tenant.ok() ? service_->RegisterStream(this) : tenant.status();
  if (admitted.ok()) {
    tenant_ = *std::move(tenant);
  } else {
    if (absl::IsResourceExhausted(admitted)) {
      context->AddTrailingMetadata(kRetryDelayMetadataKey,
                                   absl::StrCat(service_->options().overload_retry_delay_ms));
    }
    absl::MutexLock lock(&mu_);
    end_status_ = ToGrpcStatus(admitted);
  }
  Pump();
}

void StreamSceneReactor::PinForEnd(const grpc::Status& status) {
  absl::MutexLock lock(&mu_);
  PinLocked();
  if (!end_status_.has_value()) end_status_ = status;
}

void StreamSceneReactor::EndUnpin() {
  Pump();
  Unpin();
}

void StreamSceneReactor::OnReadDone(bool ok) {
  TakeBackFromGrpc(&frame_);
  // The read stays in flight until HandleFrame is done with frame_: a Pump from another thread
  // meanwhile must not StartRead into it.
  if (ok) HandleFrame();
  {
    absl::MutexLock lock(&mu_);
    reading_ = false;
    if (!ok) reads_done_ = true;
  }
  Pump();
}

void StreamSceneReactor::HandleFrame() {
  const std::string frame_session = frame_.session_id().empty() ? metadata_session_id_
                                                                 : frame_.session_id();
  const int64_t timestamp_us = frame_.timestamp_us();
  absl::StatusOr<FrameRequest> request =
      FrameFromProto(std::move(frame_), tenant_, metadata_session_id_);
  frame_.Clear();
  uint64_t sequence = 0;
  absl::Status refused = request.status();
  {
    absl::MutexLock lock(&mu_);
    sequence = next_sequence_++;
    slots_.emplace_back();
    if (refused.ok()) refused = CheckSessionLocked(request->session_id);
  }
  if (!refused.ok()) service_->observer()->OnRejected(RejectReason::kInvalidFrame);
  const int64_t bytes = refused.ok() ? EncodedBytes(*request) : 0;
  if (refused.ok()) refused = service_->TakeFrameBytes(bytes);  // counts its own refusal
  if (!refused.ok()) {
    Complete(sequence, ErrorResult(frame_session, timestamp_us, refused,
                                   service_->options().overload_retry_delay_ms));
    return;
  }
  request->cancelled = call_cancelled_;
  {
    absl::MutexLock lock(&mu_);
    PinLocked();  // held by the core's callback
    if (decoding_) {
      held_.emplace(HeldFrame{sequence, *std::move(request), bytes});
      return;
    }
    decoding_ = true;
  }
  SubmitFrame(sequence, *std::move(request), bytes);
}

absl::Status StreamSceneReactor::CheckSessionLocked(const std::string& session_id) {
  if (session_id_.empty()) {
    session_id_ = session_id;
  } else if (session_id != session_id_) {
    return absl::InvalidArgumentError(absl::StrCat(
        "session_id: this stream carries session \"", session_id_, "\"; the frame names \"",
        session_id, "\" (one stream per scene)"));
  }
  return absl::OkStatus();
}

void StreamSceneReactor::SubmitFrame(uint64_t sequence, FrameRequest request, int64_t bytes) {
  const std::string session_id = request.session_id;
  const int64_t timestamp_us = request.timestamp_us;
  auto done = [this, sequence, session_id, timestamp_us](absl::StatusOr<FrameResult> result) {
    v1::FrameResult wire;
    if (result.ok()) {
      ResultToProto(*result, &wire);
    } else {
      wire = ErrorResult(session_id, timestamp_us, result.status(),
                         service_->options().overload_retry_delay_ms);
    }
    Complete(sequence, std::move(wire));
    Unpin();
  };
  // Runs before `done`, while its pin holds this reactor; the images' bytes are freed by then.
  auto decoded = [this, bytes] {
    service_->GiveFrameBytes(bytes);
    OnDecoded();
  };
  const absl::Status refused =
      service_->Submit(std::move(request), std::move(done), std::move(decoded));
  if (refused.ok()) return;
  // Neither callback will run. The batcher has counted its own refusal.
  service_->GiveFrameBytes(bytes);
  Complete(sequence, ErrorResult(session_id, timestamp_us, refused,
                                 service_->options().overload_retry_delay_ms));
  OnDecoded();
  Unpin();
}

void StreamSceneReactor::OnDecoded() {
  std::optional<HeldFrame> next;
  {
    absl::MutexLock lock(&mu_);
    decoding_ = held_.has_value();
    next.swap(held_);
  }
  if (!next.has_value()) {
    Pump();  // a read may have waited for the held frame to leave
  } else if (call_cancelled_->load()) {
    // The call was cancelled while the frame was held: it is answered as the batcher answers a
    // cancelled frame, without entering the session's queue, where it would hold a place that a
    // client resuming the session in a new stream may already need.
    service_->GiveFrameBytes(next->bytes);
    Complete(next->sequence, ErrorResult(next->request.session_id, next->request.timestamp_us,
                                         CancelledBeforeRunning(),
                                         service_->options().overload_retry_delay_ms));
    OnDecoded();
    Unpin();
  } else {
    SubmitFrame(next->sequence, std::move(next->request), next->bytes);
  }
}

void StreamSceneReactor::Complete(uint64_t sequence, v1::FrameResult result) {
  {
    absl::MutexLock lock(&mu_);
    slots_[sequence - first_slot_] = std::move(result);
    const absl::Time now = absl::Now();
    while (!slots_.empty() && slots_.front().has_value()) {
      writable_.push_back(*std::move(slots_.front()));
      writable_since_.push_back(now);
      slots_.pop_front();
      ++first_slot_;
    }
  }
  Pump();
}

void StreamSceneReactor::Pump() {
  bool start_write = false;
  bool start_read = false;
  std::optional<grpc::Status> finish;
  {
    absl::MutexLock lock(&mu_);
    if (finished_) return;
    if (cancelled_) {
      if (!writing_ && !starting_read_) {
        finished_ = true;
        finish = grpc::Status::CANCELLED;
      }
    } else {
      if (!writing_ && !writable_.empty()) {
        write_ = std::move(writable_.front());
        writable_.pop_front();
        write_since_ = writable_since_.front();
        writable_since_.pop_front();
        writing_ = start_write = true;
      }
      const size_t in_flight = slots_.size() + writable_.size() + (writing_ ? 1 : 0);
      if (!reading_ && !held_.has_value() && !reads_done_ && !end_status_.has_value() &&
          in_flight < static_cast<size_t>(service_->options().max_frames_in_flight_per_stream)) {
        reading_ = starting_read_ = start_read = true;
      }
      if (!writing_ && !starting_read_ && in_flight == 0 && (reads_done_ || end_status_.has_value())) {
        finished_ = true;
        finish = end_status_.value_or(grpc::Status::OK);
      }
    }
  }
  if (start_write) {
    HandOffToGrpc(&write_);
    StartWrite(&write_);
  }
  if (start_read) {
    HandOffToGrpc(&frame_);
    StartRead(&frame_);
    {
      absl::MutexLock lock(&mu_);
      starting_read_ = false;
    }
    Pump();  // a Finish may have waited for the read to be started
  }
  if (finish.has_value()) Finish(*finish);
}

void StreamSceneReactor::OnWriteDone(bool ok) {
  TakeBackFromGrpc(&write_);
  if (!ok) call_cancelled_->store(true);
  {
    absl::MutexLock lock(&mu_);
    writing_ = false;
    if (!ok) cancelled_ = true;
    if (ok) service_->observer()->OnResultWritten(absl::ToInt64Microseconds(absl::Now() - write_since_));
  }
  Pump();
}

void StreamSceneReactor::OnCancel() {
  call_cancelled_->store(true);
  {
    absl::MutexLock lock(&mu_);
    cancelled_ = true;
  }
  Pump();
}

void StreamSceneReactor::OnDone() {
  service_->UnregisterStream(this);
  Done();
}

}  // namespace mambabev::server
