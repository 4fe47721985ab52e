// Records a scene as it was served into an MCAP file (mcap_writer.h) that Foxglove, Lichtblick
// and Rerun open with no plug-in: JSON message encoding, Foxglove's schema names, and JSON
// Schemas of the fields written; the messages are foxglove/scene_messages.h's, as the server's
// live viewer sends them.
//
// Topics:
//   /tf                         foxglove.FrameTransform  world -> ego (the frame's ego pose) and
//                                                        ego -> each camera (cam_to_ego)
//   /<camera>/image             foxglove.CompressedImage the frame's JPEG or PNG bytes as sent
//                                                        (raw RGB frames have none)
//   /<camera>/calibration       foxglove.CameraCalibration
//   /detections                 foxglove.SceneUpdate     the result's detections, plan and ego
// Every message's log and publish time is the frame's timestamp (ns).
//
// Threading: one thread at a time.
#pragma once

#include <map>
#include <string>

#include "client/mcap/mcap_writer.h"
#include "mambabev/v1/mambabev.pb.h"

namespace mambabev::client {

class SceneRecorder {
 public:
  // Creates `path`. false (error() says why) when it cannot be written.
  bool Open(const std::string& path);
  // The frame's cameras and ego pose, as sent.
  bool RecordFrame(const v1::Frame& frame);
  // The detections (and plan) of `result`, at its timestamp_us. Results that are not OK record
  // nothing.
  bool RecordResult(const v1::FrameResult& result);
  // Finishes the file (summary and indexes).
  bool Close();

  const std::string& error() const { return writer_.error(); }

 private:
  // The channel of `topic`, added with `schema` on first use.
  uint16_t Channel(const std::string& topic, const std::string& schema);

  McapWriter writer_;
  std::map<std::string, uint16_t> schemas_;   // by name
  std::map<std::string, uint16_t> channels_;  // by topic
};

}  // namespace mambabev::client
