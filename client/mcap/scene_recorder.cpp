#include "client/mcap/scene_recorder.h"

#include <cstdint>

#include <nlohmann/json.hpp>

#include "foxglove/scene_messages.h"

namespace mambabev::client {
namespace {

uint64_t Nanoseconds(int64_t timestamp_us) { return static_cast<uint64_t>(timestamp_us) * 1000u; }

}  // namespace

bool SceneRecorder::Open(const std::string& path) { return writer_.Open(path, {}); }

uint16_t SceneRecorder::Channel(const std::string& topic, const std::string& schema) {
  auto found = channels_.find(topic);
  if (found != channels_.end()) return found->second;
  auto s = schemas_.find(schema);
  if (s == schemas_.end()) {
    s = schemas_.emplace(schema, writer_.AddSchema(schema, "jsonschema", foxglove::SchemaText(schema))).first;
  }
  return channels_[topic] = writer_.AddChannel(topic, "json", s->second);
}

bool SceneRecorder::RecordFrame(const v1::Frame& frame) {
  const int64_t timestamp_us = frame.timestamp_us();
  const uint64_t t = Nanoseconds(timestamp_us);
  const uint16_t tf = Channel("/tf", foxglove::kFrameTransformSchema);
  auto write = [&](uint16_t channel, const nlohmann::json& message) {
    return writer_.Write(channel, t, t, message.dump());
  };
  bool ok = write(tf, foxglove::FrameTransform(timestamp_us, "world", "ego", frame.ego_pose()));
  for (const v1::Camera& camera : frame.cameras()) {
    ok = ok && write(tf, foxglove::FrameTransform(timestamp_us, "ego", camera.name(),
                                                  camera.cam_to_ego()));
    if (foxglove::CompressedImageFormat(camera) != nullptr) {
      ok = ok && write(Channel("/" + camera.name() + "/image", foxglove::kCompressedImageSchema),
                       foxglove::CompressedImage(timestamp_us, camera));
    }
    if (camera.intrinsics_size() == 9) {
      ok = ok && write(Channel("/" + camera.name() + "/calibration",
                               foxglove::kCameraCalibrationSchema),
                       foxglove::CameraCalibration(timestamp_us, camera));
    }
  }
  return ok;
}

bool SceneRecorder::RecordResult(const v1::FrameResult& result) {
  if (result.status().code() != 0) return writer_.ok();
  const uint64_t t = Nanoseconds(result.timestamp_us());
  return writer_.Write(Channel("/detections", foxglove::kSceneUpdateSchema), t, t,
                       foxglove::SceneUpdate(result).dump());
}

bool SceneRecorder::Close() { return writer_.Close(); }

}  // namespace mambabev::client
