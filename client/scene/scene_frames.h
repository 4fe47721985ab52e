// Scene directories (scene, docs/scene_format.md) as wire frames (proto v1.Frame).
//
// Field mapping: timestamp_us, ego_pose (ego -> global), per camera name / width / height /
// intrinsics (row-major K) / cam_to_ego and the image file's bytes as they are on disk (encoding
// from the file's signature: JPEG or PNG), CAN velocity / acceleration / yaw rate (as
// rotation_rate.z), and the driving command: the scene's number + 1 (0 turn right ->
// DRIVING_COMMAND_TURN_RIGHT = 1, 1 turn left -> TURN_LEFT = 2, 2 go straight -> GO_STRAIGHT = 3;
// the wire enum's 0 is UNSPECIFIED). session_id, start_of_scene and options are the caller's.
//
// Threading: pure functions (they read files).
#pragma once

#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "mambabev/v1/mambabev.pb.h"
#include "scene/scene.h"

namespace mambabev::client {

// The encoding of an encoded image from its first bytes; UNSPECIFIED when neither JPEG nor PNG.
v1::ImageEncoding EncodingFromSignature(std::string_view bytes);

// `frame` of the scene stored in `scene_dir`, images read from their files. NotFound for an
// unreadable image file, InvalidArgument for one that is neither JPEG nor PNG.
absl::StatusOr<v1::Frame> SceneFrameToWire(const Frame& frame, const std::string& scene_dir);

// A valid session id ([A-Za-z0-9._:-], 1 to 128 characters) made from a scene name: other
// characters become '_', an empty name "scene", longer names are cut.
std::string SessionIdFromName(const std::string& name);

}  // namespace mambabev::client
