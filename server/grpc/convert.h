// The one place where the wire format (mambabev.v1 protobuf messages, grpc::Status) meets the
// server's domain types (server/core/frame.h, absl::Status).
//
// Checks made here are the wire-level ones only: required messages present, repeated fields of a
// fixed length, enum values known, the session id agreeing with the call's metadata. Every value
// check (finite numbers, unit quaternions, camera names, image sizes, option ranges) belongs to
// the core's frame validator, so it applies to every entry point alike.
//
// Threading: pure functions.
#pragma once

#include <cstdint>
#include <string>

#include <grpcpp/support/status.h>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "mambabev/v1/mambabev.pb.h"
#include "server/core/frame.h"
#include "server/core/model_info.h"
#include "server/core/session_store.h"

namespace mambabev::server {

// Request metadata naming the session, sent by the client on every call (for routing).
inline constexpr char kSessionIdMetadataKey[] = "x-session-id";
// Request metadata naming the caller's tenant. Set by the authentication layer in front of the
// server (which must strip it from untrusted clients); absent means tenant "".
inline constexpr char kTenantMetadataKey[] = "x-mambabev-tenant";
// Trailing metadata of a RESOURCE_EXHAUSTED call: suggested wait before retrying, decimal ms.
inline constexpr char kRetryDelayMetadataKey[] = "retry-delay-ms";

// The session a call names: `in_message` (the request's session_id field) or, when that is
// empty, `in_metadata` (x-session-id). INVALID_ARGUMENT when both are empty or when they differ;
// the id's characters are the core's check (ValidateSessionId).
absl::StatusOr<std::string> ResolveSessionId(absl::string_view in_message,
                                             absl::string_view in_metadata);

// Converts a frame, moving its image bytes out of `frame` (which is left valid but unspecified).
// The session id is resolved as ResolveSessionId does. INVALID_ARGUMENT names the proto field
// in the core's style
// ("cameras[1].intrinsics: must have 9 values; was 4").
absl::StatusOr<FrameRequest> FrameFromProto(v1::Frame&& frame, absl::string_view tenant,
                                            absl::string_view metadata_session_id);

// Fills `out` (cleared first) from `result`; status OK. Global boxes, forecasts, plans and global
// trajectory points are written when present.
void ResultToProto(const FrameResult& result, v1::FrameResult* out);

// Session and model descriptions.
v1::SessionInfo SessionInfoToProto(const SessionInfo& info);
// `max_batch_size` comes from the batcher's options.
v1::ModelInfo ModelInfoToProto(const ModelInfo& info, int max_batch_size);

// A per-frame status: same code and message; `retry_delay_ms` only for RESOURCE_EXHAUSTED.
v1::Status StatusToProto(const absl::Status& status, int64_t retry_delay_ms);

// A failed frame's result: session id, timestamp and the status, no detections.
v1::FrameResult ErrorResult(const std::string& session_id, int64_t timestamp_us,
                            const absl::Status& status, int64_t retry_delay_ms);

// Same code (absl and gRPC share the canonical code numbers) and message.
grpc::Status ToGrpcStatus(const absl::Status& status);

}  // namespace mambabev::server
