// A served scene as Foxglove's messages (docs.foxglove.dev, "Message schemas") in JSON: what the
// MCAP recorder (client/mcap) writes and the live viewer (server/viewer) sends, so a recording
// and a live session look the same in Foxglove Studio, Lichtblick and the built-in page.
//
// Frame ids: "world" the global frame, "ego" the vehicle, each camera's name.
//   foxglove.SceneUpdate       a result: one entity per detection in the ego frame (a cube with
//                              a colour per class; class, score and attribute in its metadata; a
//                              velocity arrow; a line strip per forecast mode), then the ego
//                              entity, last (its box, the planned trajectory when the result
//                              has one); every update first deletes all the last one's entities
//   foxglove.FrameTransform    a pose as parent -> child
//   foxglove.CompressedImage   a camera's JPEG or PNG bytes as sent (base64)
//   foxglove.CameraCalibration a camera's K as sent, P = [K | 0]
// Timestamps are the frame's (microseconds in, {sec, nsec} out).
//
// Threading: pure functions.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include <nlohmann/json.hpp>

#include "mambabev/v1/mambabev.pb.h"

namespace mambabev::foxglove {

inline constexpr char kSceneUpdateSchema[] = "foxglove.SceneUpdate";
inline constexpr char kFrameTransformSchema[] = "foxglove.FrameTransform";
inline constexpr char kCompressedImageSchema[] = "foxglove.CompressedImage";
inline constexpr char kCameraCalibrationSchema[] = "foxglove.CameraCalibration";

// The JSON Schema (draft "jsonschema" encoding) of the fields these functions write, under one of
// the schema names above; viewers pick the panel by the name, the schema describes the JSON.
std::string SchemaText(const std::string& schema_name);

// The scene of an OK result at its timestamp_us.
nlohmann::json SceneUpdate(const v1::FrameResult& result);

// `pose` (child -> parent, as the wire's cam_to_ego and ego_pose are) at `timestamp_us`.
nlohmann::json FrameTransform(int64_t timestamp_us, const std::string& parent_frame_id,
                              const std::string& child_frame_id, const v1::Pose& pose);

// "jpeg", "png", or nullptr for a raw RGB camera (which has no CompressedImage).
const char* CompressedImageFormat(const v1::Camera& camera);
// The camera's bytes as sent; only for a camera with a CompressedImageFormat.
nlohmann::json CompressedImage(int64_t timestamp_us, const v1::Camera& camera);
// `data` ("jpeg" or "png" bytes, `format`) as camera `frame_id`'s image.
nlohmann::json CompressedImage(int64_t timestamp_us, const std::string& frame_id,
                               const char* format, std::string_view data);
// Only for a camera with 9 intrinsics.
nlohmann::json CameraCalibration(int64_t timestamp_us, const v1::Camera& camera);

}  // namespace mambabev::foxglove
