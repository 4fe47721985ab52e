// What a session's next frame needs from its past, as bytes another replica can restore: the BEV
// map (float16 on the wire), the pose and timestamp of the last committed frame, the scene's
// position, and the fingerprint of the model that produced the map (ModelFingerprint), so a map is
// never fused by a network it does not belong to.
//
// Encoding (little-endian; docs/operations.md, "Session state on Redis"):
//   magic "MBEVSS" u16 version=1
//   str model_fingerprint, str tenant, str session_id          (str: u32 length + bytes)
//   i64 scene_start_timestamp_us, previous_timestamp_us, frame_index, frames_processed
//   f64[3] translation, f64[4] rotation (w, x, y, z)
//   i64 cells, i64 embed_dims, then cells * embed_dims float16 values
//   u32 CRC-32 (zlib's) of everything before it
// Decoding is strict: a wrong magic, version, length, trailing byte or CRC is kCorrupt; another
// model's fingerprint kOtherModel; a map of another size kWrongSize; a tenant or session id that
// is not the one asked for kOtherSession. A refused snapshot is never partly used.
//
// Threading: pure functions, safe on any thread.
#pragma once

#include <ATen/core/Tensor.h>

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "model/core/config.h"
#include "model/core/ego_motion.h"

namespace mambabev::server {

struct SessionSnapshot {
  std::string tenant;
  std::string session_id;
  std::string model_fingerprint;
  int64_t scene_start_timestamp_us = -1;
  int64_t previous_timestamp_us = -1;  // of the last committed frame
  int64_t frame_index = -1;            // of the last committed frame in its scene
  int64_t frames_processed = 0;
  Pose previous_pose;                  // of the last committed frame (ego -> global)
  // [cells, embed_dims], any floating dtype and device when encoding (shared, never modified);
  // float32 CPU after decoding.
  at::Tensor bev;
};

// Why a stored snapshot was not used.
enum class SnapshotRefusal { kCorrupt, kOtherModel, kWrongSize, kOtherSession };
const char* ToString(SnapshotRefusal refusal);  // "corrupt", "other_model", ...

// What the decoder checks a snapshot against.
struct SnapshotExpectation {
  std::string tenant;
  std::string session_id;
  std::string model_fingerprint;
  int64_t cells = 0;       // bev_h * bev_w
  int64_t embed_dims = 0;
};

// The size of every snapshot that meets `expect` (its encoding has no variable part left).
size_t EncodedSnapshotBytes(const SnapshotExpectation& expect);

// The encoded bytes. Copies the map to the CPU as float16. Throws c10::Error only if LibTorch
// fails (out of memory).
std::string EncodeSnapshot(const SessionSnapshot& snapshot);

// The snapshot, or the refusal and a message naming what did not match.
struct SnapshotDecodeError {
  SnapshotRefusal refusal = SnapshotRefusal::kCorrupt;
  std::string message;
};
struct DecodedSnapshot {
  std::optional<SessionSnapshot> snapshot;  // set, or `error` says why not
  SnapshotDecodeError error;
};
DecodedSnapshot DecodeSnapshot(std::string_view bytes, const SnapshotExpectation& expect);

// The identity of a network's state: SHA-256 (hex) of the config's canonical JSON and the weights'
// identity. Equal only for the same architecture and the same weights.
std::string ModelFingerprint(const ModelConfig& config, const std::string& weights_identity);

}  // namespace mambabev::server
