#include "server/core/server_observer.h"

namespace mambabev::server {

const char* ToString(RejectReason reason) {
  switch (reason) {
    case RejectReason::kInvalidFrame:
      return "invalid_frame";
    case RejectReason::kMissingHead:
      return "missing_head";
    case RejectReason::kUnknownSession:
      return "unknown_session";
    case RejectReason::kStaleTimestamp:
      return "stale_timestamp";
    case RejectReason::kQueueFull:
      return "queue_full";
    case RejectReason::kSessionQueueFull:
      return "session_queue_full";
    case RejectReason::kSessionsFull:
      return "sessions_full";
    case RejectReason::kTenantSessionsFull:
      return "tenant_sessions_full";
    case RejectReason::kTenantQueueFull:
      return "tenant_queue_full";
    case RejectReason::kRateLimited:
      return "rate_limited";
    case RejectReason::kFrameBytesFull:
      return "frame_bytes_full";
    case RejectReason::kUnavailable:
      return "unavailable";
  }
  return "unknown";
}

const char* ToString(SessionEndReason reason) {
  switch (reason) {
    case SessionEndReason::kEndedByClient:
      return "ended_by_client";
    case SessionEndReason::kIdleTtl:
      return "idle_ttl";
    case SessionEndReason::kLruEviction:
      return "lru_eviction";
    case SessionEndReason::kSceneRestart:
      return "scene_restart";
  }
  return "unknown";
}

const char* ToString(HistoryResetReason reason) {
  switch (reason) {
    case HistoryResetReason::kNone:
      return "none";
    case HistoryResetReason::kStartOfScene:
      return "start_of_scene";
    case HistoryResetReason::kTimeGap:
      return "time_gap";
    case HistoryResetReason::kEgoJump:
      return "ego_jump";
  }
  return "unknown";
}

const char* ToString(StateLoadOutcome outcome) {
  switch (outcome) {
    case StateLoadOutcome::kRestored:
      return "restored";
    case StateLoadOutcome::kMissing:
      return "missing";
    case StateLoadOutcome::kCorrupt:
      return "corrupt";
    case StateLoadOutcome::kOtherModel:
      return "other_model";
    case StateLoadOutcome::kWrongSize:
      return "wrong_size";
    case StateLoadOutcome::kOtherSession:
      return "other_session";
    case StateLoadOutcome::kNoRoom:
      return "no_room";
    case StateLoadOutcome::kFailed:
      return "failed";
  }
  return "unknown";
}

const char* ToString(StateSaveOutcome outcome) {
  switch (outcome) {
    case StateSaveOutcome::kSaved:
      return "saved";
    case StateSaveOutcome::kFailed:
      return "failed";
    case StateSaveOutcome::kDropped:
      return "dropped";
    case StateSaveOutcome::kUnsaved:
      return "unsaved";
  }
  return "unknown";
}

absl::StatusCode StatusCodeOf(RejectReason reason) {
  switch (reason) {
    case RejectReason::kInvalidFrame:
      return absl::StatusCode::kInvalidArgument;
    case RejectReason::kUnknownSession:
    case RejectReason::kMissingHead:
      return absl::StatusCode::kFailedPrecondition;
    case RejectReason::kStaleTimestamp:
      return absl::StatusCode::kOutOfRange;
    case RejectReason::kQueueFull:
    case RejectReason::kSessionQueueFull:
    case RejectReason::kSessionsFull:
    case RejectReason::kTenantSessionsFull:
    case RejectReason::kTenantQueueFull:
    case RejectReason::kRateLimited:
    case RejectReason::kFrameBytesFull:
      return absl::StatusCode::kResourceExhausted;
    case RejectReason::kUnavailable:
      return absl::StatusCode::kUnavailable;
  }
  return absl::StatusCode::kUnknown;
}

ServerObserver* NoOpObserver() {
  static ServerObserver* const kObserver = new ServerObserver();
  return kObserver;
}

}  // namespace mambabev::server
