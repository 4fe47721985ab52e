#include "server/grpc/convert.h"

#include <utility>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

namespace mambabev::server {
namespace {

// ModelLoader's identity of seeded random weights ("random-init:seed=N").
constexpr char kRandomWeightsPrefix[] = "random-init:";

std::array<double, 3> FromProto(const v1::Vector3& v) { return {v.x(), v.y(), v.z()}; }

void ToProto(const std::array<double, 3>& v, v1::Vector3* out) {
  out->set_x(v[0]);
  out->set_y(v[1]);
  out->set_z(v[2]);
}

absl::StatusOr<Pose> PoseFromProto(const v1::Pose& pose, bool present, const std::string& field) {
  if (!present) return absl::InvalidArgumentError(absl::StrCat(field, ": is required"));
  if (!pose.has_rotation()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".rotation: is required"));
  }
  Pose out;
  out.translation = FromProto(pose.translation());
  const v1::Quaternion& q = pose.rotation();
  out.rotation = {q.w(), q.x(), q.y(), q.z()};
  return out;
}

absl::StatusOr<ImageEncoding> EncodingFromProto(v1::ImageEncoding encoding,
                                               const std::string& field) {
  switch (encoding) {
    case v1::IMAGE_ENCODING_JPEG:
      return ImageEncoding::kJpeg;
    case v1::IMAGE_ENCODING_PNG:
      return ImageEncoding::kPng;
    case v1::IMAGE_ENCODING_RAW_RGB8:
      return ImageEncoding::kRawRgb8;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, ": must be IMAGE_ENCODING_JPEG, IMAGE_ENCODING_PNG or "
                              "IMAGE_ENCODING_RAW_RGB8; was ",
                       static_cast<int>(encoding)));
  }
}

v1::DrivingCommand CommandToProto(DrivingCommand command) {
  switch (command) {
    case DrivingCommand::kTurnRight:
      return v1::DRIVING_COMMAND_TURN_RIGHT;
    case DrivingCommand::kTurnLeft:
      return v1::DRIVING_COMMAND_TURN_LEFT;
    case DrivingCommand::kGoStraight:
      return v1::DRIVING_COMMAND_GO_STRAIGHT;
  }
  return v1::DRIVING_COMMAND_UNSPECIFIED;
}

void PointsToProto(const std::vector<TrajectoryPoint>& points,
                   google::protobuf::RepeatedPtrField<v1::TrajectoryPoint>* out) {
  out->Reserve(static_cast<int>(points.size()));
  for (const TrajectoryPoint& p : points) {
    v1::TrajectoryPoint* q = out->Add();
    q->set_timestamp_us(p.timestamp_us);
    q->mutable_ego_position()->set_x(p.ego[0]);
    q->mutable_ego_position()->set_y(p.ego[1]);
    if (p.global.has_value()) {
      q->mutable_global_position()->set_x((*p.global)[0]);
      q->mutable_global_position()->set_y((*p.global)[1]);
    }
  }
}

void PlanToProto(const PlannedTrajectory& plan, v1::PlannedTrajectory* out) {
  out->set_command(CommandToProto(plan.command));
  PointsToProto(plan.points, out->mutable_points());
}

absl::StatusOr<DrivingCommand> CommandFromProto(v1::DrivingCommand command) {
  switch (command) {
    case v1::DRIVING_COMMAND_UNSPECIFIED:
    case v1::DRIVING_COMMAND_GO_STRAIGHT:
      return DrivingCommand::kGoStraight;
    case v1::DRIVING_COMMAND_TURN_LEFT:
      return DrivingCommand::kTurnLeft;
    case v1::DRIVING_COMMAND_TURN_RIGHT:
      return DrivingCommand::kTurnRight;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("command: must be a DrivingCommand value; was ", static_cast<int>(command)));
  }
}

absl::StatusOr<CameraInput> CameraFromProto(v1::Camera&& camera, int index) {
  const std::string field = absl::StrCat("cameras[", index, "]");
  CameraInput out;
  out.name = camera.name();
  absl::StatusOr<ImageEncoding> encoding =
      EncodingFromProto(camera.encoding(), field + ".encoding");
  if (!encoding.ok()) return encoding.status();
  out.encoding = *encoding;
  out.width = camera.width();
  out.height = camera.height();
  if (camera.intrinsics_size() != 9) {
    return absl::InvalidArgumentError(absl::StrCat(field, ".intrinsics: must have 9 values; was ",
                                                   camera.intrinsics_size()));
  }
  for (int i = 0; i < 9; ++i) out.intrinsics[i] = camera.intrinsics(i);
  absl::StatusOr<Pose> pose =
      PoseFromProto(camera.cam_to_ego(), camera.has_cam_to_ego(), field + ".cam_to_ego");
  if (!pose.ok()) return pose.status();
  out.cam_to_ego = *pose;
  out.data = std::move(*camera.mutable_data());
  return out;
}

void BoxToProto(const Box3d& box, v1::Box3d* out) {
  ToProto(box.center, out->mutable_center());
  out->set_width(box.size[0]);
  out->set_length(box.size[1]);
  out->set_height(box.size[2]);
  out->set_yaw(box.yaw);
  out->mutable_velocity()->set_x(box.velocity[0]);
  out->mutable_velocity()->set_y(box.velocity[1]);
}

}  // namespace

absl::StatusOr<std::string> ResolveSessionId(absl::string_view in_message,
                                             absl::string_view in_metadata) {
  if (in_message.empty() && in_metadata.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "session_id: is required (in the message or as ", kSessionIdMetadataKey, " metadata)"));
  }
  if (!in_message.empty() && !in_metadata.empty() && in_message != in_metadata) {
    return absl::InvalidArgumentError(absl::StrCat("session_id: \"", in_message, "\" differs from ",
                                                   kSessionIdMetadataKey, " metadata \"",
                                                   in_metadata, "\""));
  }
  return std::string(in_message.empty() ? in_metadata : in_message);
}

absl::StatusOr<FrameRequest> FrameFromProto(v1::Frame&& frame, absl::string_view tenant,
                                            absl::string_view metadata_session_id) {
  FrameRequest out;
  absl::StatusOr<std::string> session = ResolveSessionId(frame.session_id(), metadata_session_id);
  if (!session.ok()) return session.status();
  out.session_id = *std::move(session);
  out.tenant = std::string(tenant);
  out.timestamp_us = frame.timestamp_us();
  out.start_of_scene = frame.start_of_scene();
  absl::StatusOr<Pose> ego = PoseFromProto(frame.ego_pose(), frame.has_ego_pose(), "ego_pose");
  if (!ego.ok()) return ego.status();
  out.ego_pose = *ego;
  if (frame.has_can()) {
    CanSignals can;
    can.velocity_mps = FromProto(frame.can().velocity_mps());
    can.acceleration_mps2 = FromProto(frame.can().acceleration_mps2());
    can.rotation_rate_radps = FromProto(frame.can().rotation_rate_radps());
    out.can = can;
  }
  absl::StatusOr<DrivingCommand> command = CommandFromProto(frame.command());
  if (!command.ok()) return command.status();
  out.command = *command;
  out.cameras.reserve(frame.cameras_size());
  for (int i = 0; i < frame.cameras_size(); ++i) {
    absl::StatusOr<CameraInput> camera = CameraFromProto(std::move(*frame.mutable_cameras(i)), i);
    if (!camera.ok()) return camera.status();
    out.cameras.push_back(*std::move(camera));
  }
  const v1::FrameOptions& options = frame.options();
  out.options.score_threshold = options.score_threshold();
  out.options.max_detections = options.max_detections();
  out.options.want_forecasts = options.want_forecasts();
  out.options.want_plan = options.want_plan();
  out.options.want_global = options.want_global();
  out.options.want_all_plans = options.want_all_plans();
  return out;
}

void ResultToProto(const FrameResult& result, v1::FrameResult* out) {
  out->Clear();
  out->set_session_id(result.session_id);
  out->set_frame_index(result.frame_index);
  out->set_timestamp_us(result.timestamp_us);
  out->mutable_status()->set_code(0);
  out->set_used_history(result.used_history);
  out->set_restored_history(result.restored_history);
  out->set_batch_size(result.batch_size);
  out->set_server_id(result.server_id);
  v1::StageTimings* timings = out->mutable_timings();
  timings->set_queue_us(result.timings.queue_us);
  timings->set_preprocess_us(result.timings.preprocess_us);
  timings->set_inference_us(result.timings.inference_us);
  timings->set_total_us(result.timings.total_us);
  out->mutable_detections()->Reserve(static_cast<int>(result.detections.size()));
  for (const Detection& d : result.detections) {
    v1::Detection* p = out->add_detections();
    p->set_label(d.label);
    p->set_class_name(d.class_name);
    p->set_score(d.score);
    BoxToProto(d.ego, p->mutable_ego_box());
    if (d.global.has_value()) BoxToProto(*d.global, p->mutable_global_box());
    p->set_attribute(d.attribute);
    for (const Forecast& f : d.forecasts) {
      v1::Forecast* forecast = p->add_forecasts();
      forecast->set_probability(f.probability);
      PointsToProto(f.points, forecast->mutable_points());
    }
  }
  if (result.plan.has_value()) PlanToProto(*result.plan, out->mutable_plan());
  for (const PlannedTrajectory& plan : result.all_plans) PlanToProto(plan, out->add_all_plans());
}

v1::SessionInfo SessionInfoToProto(const SessionInfo& info) {
  v1::SessionInfo out;
  out.set_session_id(info.session_id);
  out.set_frames_processed(info.frames_processed);
  out.set_frame_index(info.frame_index);
  out.set_last_timestamp_us(info.last_timestamp_us);
  out.set_state_bytes(info.state_bytes);
  out.set_idle_us(info.idle_us);
  out.set_frames_queued(info.queued_frames);
  out.set_has_history(info.has_history);
  out.set_scene_start_timestamp_us(info.scene_start_timestamp_us);
  return out;
}

v1::ModelInfo ModelInfoToProto(const ModelInfo& info, int max_batch_size) {
  v1::ModelInfo out;
  out.set_preset(info.preset);
  for (const std::string& name : info.class_names) out.add_class_names(name);
  out.set_bev_h(static_cast<int32_t>(info.bev_h));
  out.set_bev_w(static_cast<int32_t>(info.bev_w));
  ToProto({info.pc_range[0], info.pc_range[1], info.pc_range[2]}, out.mutable_range_min());
  ToProto({info.pc_range[3], info.pc_range[4], info.pc_range[5]}, out.mutable_range_max());
  out.set_cell_size_x_m(info.cell_size_x_m);
  out.set_cell_size_y_m(info.cell_size_y_m);
  out.set_num_cameras(static_cast<int32_t>(info.camera_names.size()));
  for (const std::string& name : info.camera_names) out.add_camera_names(name);
  out.set_input_height(static_cast<int32_t>(info.image_height));
  out.set_input_width(static_cast<int32_t>(info.image_width));
  out.set_content_height(static_cast<int32_t>(info.content_height));
  out.set_content_width(static_cast<int32_t>(info.content_width));
  out.set_weights_id(info.weights_identity);
  out.set_random_weights(absl::StartsWith(info.weights_identity, kRandomWeightsPrefix));
  out.set_max_detections(static_cast<int32_t>(info.max_detections));
  out.set_max_batch_size(max_batch_size);
  out.set_embed_dims(static_cast<int32_t>(info.embed_dims));
  out.set_state_bytes_per_session(info.bev_state_bytes_fp32);
  out.set_has_motion_head(info.motion_head);
  out.set_has_planning_head(info.planning_head);
  out.set_future_steps(static_cast<int32_t>(info.future_steps));
  out.set_future_step_us(info.future_step_us);
  out.set_motion_modes(static_cast<int32_t>(info.motion_modes));
  return out;
}

v1::Status StatusToProto(const absl::Status& status, int64_t retry_delay_ms) {
  v1::Status out;
  out.set_code(static_cast<int32_t>(status.code()));
  out.set_message(std::string(status.message()));
  if (absl::IsResourceExhausted(status)) out.set_retry_delay_ms(retry_delay_ms);
  return out;
}

v1::FrameResult ErrorResult(const std::string& session_id, int64_t timestamp_us,
                            const absl::Status& status, int64_t retry_delay_ms) {
  v1::FrameResult out;
  out.set_session_id(session_id);
  out.set_timestamp_us(timestamp_us);
  *out.mutable_status() = StatusToProto(status, retry_delay_ms);
  return out;
}

grpc::Status ToGrpcStatus(const absl::Status& status) {
  if (status.ok()) return grpc::Status::OK;
  return grpc::Status(static_cast<grpc::StatusCode>(status.code()), std::string(status.message()));
}

}  // namespace mambabev::server
