// Domain types of one frame's journey through the server, independent of gRPC/protobuf:
// the request a client sent (already converted from the wire format) and the result returned.
// Units: metres, radians, seconds or microseconds as named; poses are ego -> global.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "model/core/config.h"
#include "model/core/ego_motion.h"

namespace mambabev::server {

enum class ImageEncoding { kJpeg, kPng, kRawRgb8 };

struct CameraInput {
  std::string name;                 // e.g. CAM_FRONT; must match the model's camera order
  ImageEncoding encoding = ImageEncoding::kJpeg;
  std::string data;                 // encoded bytes, or width*height*3 RGB bytes for kRawRgb8
  int width = 0;                    // pixels; required for kRawRgb8, checked after decoding otherwise
  int height = 0;
  std::array<double, 9> intrinsics{};  // row-major 3x3 K for the image as sent
  Pose cam_to_ego;
};

// Values are the planning head's trajectory indices (kDrivingCommands, model/core/config.h).
enum class DrivingCommand { kTurnRight = 0, kTurnLeft = 1, kGoStraight = 2 };

struct FrameOptions {
  float score_threshold = 0.0f;  // drop detections below this score, in [0, 1]
  int max_detections = 0;        // 0: the model's max_detections
  bool want_forecasts = false;   // motion forecasts per detection (needs the motion head)
  bool want_plan = false;        // planned ego trajectory (needs the planning head)
  bool want_all_plans = false;   // with want_plan: the trajectories of all three commands too
  bool want_global = false;      // also return boxes in the global frame
};

struct FrameRequest {
  std::string tenant;       // from authentication; "" when auth is off
  std::string session_id;   // non-empty, client-chosen
  int64_t timestamp_us = 0;
  bool start_of_scene = false;
  Pose ego_pose;
  std::optional<CanSignals> can;
  std::vector<CameraInput> cameras;
  DrivingCommand command = DrivingCommand::kGoStraight;
  FrameOptions options;
  // Set (by the caller, from any thread) once nobody waits for the result: a frame not yet
  // running is then answered CANCELLED without running. Null: never cancelled.
  std::shared_ptr<const std::atomic<bool>> cancelled;

  bool is_cancelled() const { return cancelled != nullptr && cancelled->load(); }
};

struct Box3d {
  std::array<double, 3> center{};  // metres
  std::array<double, 3> size{};    // w, l, h metres
  double yaw = 0.0;                // radians about z, from the frame's x axis
  std::array<double, 2> velocity{};  // vx, vy m/s
};

// A future position: time (the frame's sensor clock, microseconds) and x, y in metres.
struct TrajectoryPoint {
  int64_t timestamp_us = 0;
  std::array<double, 2> ego{};                   // this frame's ego frame
  std::optional<std::array<double, 2>> global;  // when options.want_global
};

// One motion mode of a detection.
struct Forecast {
  float probability = 0.0f;              // softmax over the detection's modes
  std::vector<TrajectoryPoint> points;   // future_steps points, 1 step apart
};

// The ego vehicle's planned path under one driving command.
struct PlannedTrajectory {
  DrivingCommand command = DrivingCommand::kGoStraight;
  std::vector<TrajectoryPoint> points;  // future_steps points, 1 step apart
};

struct Detection {
  int label = 0;              // index into ClassNames()
  std::string class_name;
  float score = 0.0f;
  Box3d ego;                  // ego frame of this frame
  std::optional<Box3d> global;  // when options.want_global
  std::string attribute;      // nuScenes default attribute from class and speed ("" if none)
  std::vector<Forecast> forecasts;  // when options.want_forecasts: descending probability
};

struct StageTimings {
  int64_t queue_us = 0;       // admitted -> picked into a batch, minus preprocess_us
  int64_t preprocess_us = 0;  // image decode, resize, normalise
  int64_t inference_us = 0;   // the batch's forward pass
  int64_t total_us = 0;       // admitted -> result ready
};

struct FrameResult {
  std::string session_id;
  int64_t frame_index = 0;    // 0-based index within the session's current scene
  int64_t timestamp_us = 0;
  std::vector<Detection> detections;  // descending score
  bool used_history = false;  // the previous BEV map was fused into this frame
  // used_history, with a map another replica left in the state tier (SessionStore::Restore).
  bool restored_history = false;
  int batch_size = 0;         // frames in the batch this one ran in
  std::string server_id;      // the server that ran it (BatcherOptions::server_id)
  StageTimings timings;
  std::optional<PlannedTrajectory> plan;   // when options.want_plan: for the frame's command
  std::vector<PlannedTrajectory> all_plans;  // when want_all_plans: every command, in enum order
};

}  // namespace mambabev::server
