#include "server/grpc/convert.h"

#include <gtest/gtest.h>

namespace mambabev::server {
namespace {

v1::Pose MakePose(double tx, double qw, double qz) {
  v1::Pose pose;
  pose.mutable_translation()->set_x(tx);
  pose.mutable_translation()->set_y(2.0);
  pose.mutable_translation()->set_z(3.0);
  pose.mutable_rotation()->set_w(qw);
  pose.mutable_rotation()->set_z(qz);
  return pose;
}

v1::Frame MakeFrame() {
  v1::Frame frame;
  frame.set_session_id("scene-1");
  frame.set_timestamp_us(1'500'000);
  frame.set_start_of_scene(true);
  *frame.mutable_ego_pose() = MakePose(10.0, 0.6, 0.8);
  for (int i = 0; i < 2; ++i) {
    v1::Camera* camera = frame.add_cameras();
    camera->set_name(i == 0 ? "CAM_FRONT" : "CAM_FRONT_RIGHT");
    camera->set_encoding(i == 0 ? v1::IMAGE_ENCODING_JPEG : v1::IMAGE_ENCODING_RAW_RGB8);
    camera->set_data(i == 0 ? "jpegbytes" : std::string(2 * 3 * 3, '\x7f'));
    camera->set_width(i == 0 ? 0 : 2);
    camera->set_height(i == 0 ? 0 : 3);
    for (int k = 0; k < 9; ++k) camera->add_intrinsics(k + 0.5);
    *camera->mutable_cam_to_ego() = MakePose(1.0 + i, 1.0, 0.0);
  }
  frame.set_command(v1::DRIVING_COMMAND_TURN_LEFT);
  frame.mutable_options()->set_score_threshold(0.25f);
  frame.mutable_options()->set_max_detections(7);
  frame.mutable_options()->set_want_global(true);
  frame.mutable_options()->set_want_plan(true);
  return frame;
}

TEST(FrameFromProtoTest, ConvertsEveryField) {
  absl::StatusOr<FrameRequest> request = FrameFromProto(MakeFrame(), "tenant-a", "");
  ASSERT_TRUE(request.ok()) << request.status();
  EXPECT_EQ(request->tenant, "tenant-a");
  EXPECT_EQ(request->session_id, "scene-1");
  EXPECT_EQ(request->timestamp_us, 1'500'000);
  EXPECT_TRUE(request->start_of_scene);
  EXPECT_EQ(request->ego_pose.translation, (std::array<double, 3>{10.0, 2.0, 3.0}));
  EXPECT_EQ(request->ego_pose.rotation, (std::array<double, 4>{0.6, 0.0, 0.0, 0.8}));
  EXPECT_FALSE(request->can.has_value());
  EXPECT_EQ(request->command, DrivingCommand::kTurnLeft);
  ASSERT_EQ(request->cameras.size(), 2u);
  EXPECT_EQ(request->cameras[0].name, "CAM_FRONT");
  EXPECT_EQ(request->cameras[0].encoding, ImageEncoding::kJpeg);
  EXPECT_EQ(request->cameras[0].data, "jpegbytes");
  EXPECT_EQ(request->cameras[1].encoding, ImageEncoding::kRawRgb8);
  EXPECT_EQ(request->cameras[1].data.size(), 18u);
  EXPECT_EQ(request->cameras[1].width, 2);
  EXPECT_EQ(request->cameras[1].height, 3);
  EXPECT_DOUBLE_EQ(request->cameras[1].intrinsics[8], 8.5);
  EXPECT_DOUBLE_EQ(request->cameras[1].cam_to_ego.translation[0], 2.0);
  EXPECT_FLOAT_EQ(request->options.score_threshold, 0.25f);
  EXPECT_EQ(request->options.max_detections, 7);
  EXPECT_TRUE(request->options.want_global);
  EXPECT_TRUE(request->options.want_plan);
  EXPECT_FALSE(request->options.want_forecasts);
}

// The image bytes change owner without a copy: the request's strings keep the frame's buffers.
TEST(FrameFromProtoTest, MovesTheImageBytesOutOfTheFrame) {
  v1::Frame frame = MakeFrame();
  frame.mutable_cameras(0)->set_data(std::string(4096, 'j'));  // beyond any small-string buffer
  const char* const bytes = frame.cameras(0).data().data();
  absl::StatusOr<FrameRequest> request = FrameFromProto(std::move(frame), "", "");
  ASSERT_TRUE(request.ok()) << request.status();
  EXPECT_EQ(request->cameras[0].data.data(), bytes);
  EXPECT_EQ(request->cameras[0].data, std::string(4096, 'j'));
}

TEST(FrameFromProtoTest, ConvertsCanSignalsWhenPresent) {
  v1::Frame frame = MakeFrame();
  frame.mutable_can()->mutable_velocity_mps()->set_x(4.5);
  frame.mutable_can()->mutable_rotation_rate_radps()->set_z(-0.1);
  absl::StatusOr<FrameRequest> request = FrameFromProto(std::move(frame), "", "");
  ASSERT_TRUE(request.ok()) << request.status();
  ASSERT_TRUE(request->can.has_value());
  EXPECT_DOUBLE_EQ(request->can->velocity_mps[0], 4.5);
  EXPECT_DOUBLE_EQ(request->can->rotation_rate_radps[2], -0.1);
  EXPECT_DOUBLE_EQ(request->can->acceleration_mps2[1], 0.0);
}

TEST(FrameFromProtoTest, UnspecifiedCommandMeansGoStraight) {
  v1::Frame frame = MakeFrame();
  frame.set_command(v1::DRIVING_COMMAND_UNSPECIFIED);
  absl::StatusOr<FrameRequest> request = FrameFromProto(std::move(frame), "", "");
  ASSERT_TRUE(request.ok()) << request.status();
  EXPECT_EQ(request->command, DrivingCommand::kGoStraight);
}

// The wire enum numbers the commands one above the planning head's trajectory index (the
// scene format's numbering), its 0 being UNSPECIFIED (planned as GO_STRAIGHT).
TEST(CommandConversionTest, WireValueIsThePlannerIndexPlusOne) {
  struct Case {
    int wire_value;
    int planner_index;
  };
  const Case cases[] = {{0, 2}, {1, 0}, {2, 1}, {3, 2}};
  for (const Case& c : cases) {
    v1::Frame frame = MakeFrame();
    frame.set_command(static_cast<v1::DrivingCommand>(c.wire_value));
    absl::StatusOr<FrameRequest> request = FrameFromProto(std::move(frame), "", "");
    ASSERT_TRUE(request.ok()) << request.status();
    EXPECT_EQ(static_cast<int>(request->command), c.planner_index) << "wire " << c.wire_value;
  }
  FrameResult result;
  for (int index = 0; index < 3; ++index) {
    result.all_plans.push_back({static_cast<DrivingCommand>(index), {}});
  }
  v1::FrameResult out;
  ResultToProto(result, &out);
  ASSERT_EQ(out.all_plans_size(), 3);
  for (int index = 0; index < 3; ++index) {
    EXPECT_EQ(static_cast<int>(out.all_plans(index).command()), index + 1);
  }
  EXPECT_EQ(v1::DRIVING_COMMAND_TURN_RIGHT, 1);
  EXPECT_EQ(v1::DRIVING_COMMAND_TURN_LEFT, 2);
  EXPECT_EQ(v1::DRIVING_COMMAND_GO_STRAIGHT, 3);
}

void ExpectInvalid(v1::Frame frame, const std::string& message) {
  absl::StatusOr<FrameRequest> request = FrameFromProto(std::move(frame), "", "");
  ASSERT_FALSE(request.ok());
  EXPECT_EQ(request.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(request.status().message(), message);
}

TEST(FrameFromProtoTest, RefusesMalformedFieldsNamingThem) {
  v1::Frame frame = MakeFrame();
  frame.clear_ego_pose();
  ExpectInvalid(frame, "ego_pose: is required");

  frame = MakeFrame();
  frame.mutable_ego_pose()->clear_rotation();
  ExpectInvalid(frame, "ego_pose.rotation: is required");

  frame = MakeFrame();
  frame.mutable_cameras(1)->clear_cam_to_ego();
  ExpectInvalid(frame, "cameras[1].cam_to_ego: is required");

  frame = MakeFrame();
  frame.mutable_cameras(1)->mutable_intrinsics()->Truncate(4);
  ExpectInvalid(frame, "cameras[1].intrinsics: must have 9 values; was 4");

  frame = MakeFrame();
  frame.mutable_cameras(0)->set_encoding(v1::IMAGE_ENCODING_UNSPECIFIED);
  ExpectInvalid(frame,
                "cameras[0].encoding: must be IMAGE_ENCODING_JPEG, IMAGE_ENCODING_PNG or "
                "IMAGE_ENCODING_RAW_RGB8; was 0");

  frame = MakeFrame();
  frame.set_command(static_cast<v1::DrivingCommand>(7));
  ExpectInvalid(frame, "command: must be a DrivingCommand value; was 7");
}

TEST(ResolveSessionIdTest, TakesTheMessageOrTheMetadata) {
  EXPECT_EQ(ResolveSessionId("a", "").value(), "a");
  EXPECT_EQ(ResolveSessionId("", "b").value(), "b");
  EXPECT_EQ(ResolveSessionId("c", "c").value(), "c");
  absl::StatusOr<std::string> both_empty = ResolveSessionId("", "");
  EXPECT_EQ(both_empty.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(both_empty.status().message(),
            "session_id: is required (in the message or as x-session-id metadata)");
  absl::StatusOr<std::string> differ = ResolveSessionId("a", "b");
  EXPECT_EQ(differ.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(differ.status().message(),
            "session_id: \"a\" differs from x-session-id metadata \"b\"");
}

TEST(FrameFromProtoTest, TakesTheSessionFromMetadataWhenTheFrameHasNone) {
  v1::Frame frame = MakeFrame();
  frame.clear_session_id();
  absl::StatusOr<FrameRequest> request = FrameFromProto(std::move(frame), "", "from-metadata");
  ASSERT_TRUE(request.ok()) << request.status();
  EXPECT_EQ(request->session_id, "from-metadata");
}

FrameResult MakeResult() {
  FrameResult result;
  result.session_id = "scene-1";
  result.frame_index = 3;
  result.timestamp_us = 2'000'000;
  result.used_history = true;
  result.batch_size = 4;
  result.server_id = "replica-2";
  result.timings = {10, 20, 30, 70};
  Detection car;
  car.label = 0;
  car.class_name = "car";
  car.score = 0.9f;
  car.ego = {{1.0, 2.0, 0.5}, {1.9, 4.5, 1.6}, 0.3, {5.0, -1.0}};
  car.global = Box3d{{101.0, 202.0, 0.5}, {1.9, 4.5, 1.6}, 1.3, {3.0, 4.0}};
  car.attribute = "vehicle.moving";
  Detection cone;
  cone.label = 9;
  cone.class_name = "traffic_cone";
  cone.score = 0.4f;
  result.detections = {car, cone};
  return result;
}

TEST(ResultToProtoTest, ConvertsEveryField) {
  v1::FrameResult out;
  out.set_frame_index(99);  // cleared first
  ResultToProto(MakeResult(), &out);
  EXPECT_EQ(out.session_id(), "scene-1");
  EXPECT_EQ(out.frame_index(), 3);
  EXPECT_EQ(out.timestamp_us(), 2'000'000);
  EXPECT_EQ(out.status().code(), 0);
  EXPECT_TRUE(out.used_history());
  EXPECT_EQ(out.batch_size(), 4);
  EXPECT_EQ(out.server_id(), "replica-2");
  EXPECT_EQ(out.timings().queue_us(), 10);
  EXPECT_EQ(out.timings().preprocess_us(), 20);
  EXPECT_EQ(out.timings().inference_us(), 30);
  EXPECT_EQ(out.timings().total_us(), 70);
  ASSERT_EQ(out.detections_size(), 2);
  const v1::Detection& car = out.detections(0);
  EXPECT_EQ(car.class_name(), "car");
  EXPECT_FLOAT_EQ(car.score(), 0.9f);
  EXPECT_DOUBLE_EQ(car.ego_box().center().y(), 2.0);
  EXPECT_DOUBLE_EQ(car.ego_box().width(), 1.9);
  EXPECT_DOUBLE_EQ(car.ego_box().length(), 4.5);
  EXPECT_DOUBLE_EQ(car.ego_box().height(), 1.6);
  EXPECT_DOUBLE_EQ(car.ego_box().yaw(), 0.3);
  EXPECT_DOUBLE_EQ(car.ego_box().velocity().x(), 5.0);
  EXPECT_DOUBLE_EQ(car.ego_box().velocity().y(), -1.0);
  ASSERT_TRUE(car.has_global_box());
  EXPECT_DOUBLE_EQ(car.global_box().center().x(), 101.0);
  EXPECT_DOUBLE_EQ(car.global_box().yaw(), 1.3);
  EXPECT_EQ(car.attribute(), "vehicle.moving");
  EXPECT_EQ(out.detections(1).label(), 9);
  EXPECT_FALSE(out.detections(1).has_global_box());
  EXPECT_EQ(out.detections(1).attribute(), "");
}

TEST(ResultToProtoTest, ConvertsForecastsAndPlans) {
  FrameResult result = MakeResult();
  TrajectoryPoint p1{2'500'000, {3.0, 2.5}, std::array<double, 2>{103.0, 202.5}};
  TrajectoryPoint p2{3'000'000, {5.0, 3.0}, std::nullopt};
  result.detections[0].forecasts = {{0.7f, {p1, p2}}, {0.3f, {p2, p1}}};
  result.plan = PlannedTrajectory{DrivingCommand::kTurnLeft, {p2}};
  result.all_plans = {{DrivingCommand::kTurnRight, {p1}}, {DrivingCommand::kTurnLeft, {p2}},
                      {DrivingCommand::kGoStraight, {p1, p2}}};
  v1::FrameResult out;
  ResultToProto(result, &out);
  const v1::Detection& car = out.detections(0);
  ASSERT_EQ(car.forecasts_size(), 2);
  EXPECT_FLOAT_EQ(car.forecasts(0).probability(), 0.7f);
  ASSERT_EQ(car.forecasts(0).points_size(), 2);
  EXPECT_EQ(car.forecasts(0).points(0).timestamp_us(), 2'500'000);
  EXPECT_DOUBLE_EQ(car.forecasts(0).points(0).ego_position().x(), 3.0);
  EXPECT_DOUBLE_EQ(car.forecasts(0).points(0).global_position().y(), 202.5);
  EXPECT_FALSE(car.forecasts(0).points(1).has_global_position());
  EXPECT_DOUBLE_EQ(car.forecasts(1).points(1).ego_position().y(), 2.5);
  EXPECT_EQ(out.detections(1).forecasts_size(), 0);
  ASSERT_TRUE(out.has_plan());
  EXPECT_EQ(out.plan().command(), v1::DRIVING_COMMAND_TURN_LEFT);
  EXPECT_EQ(out.plan().points(0).timestamp_us(), 3'000'000);
  ASSERT_EQ(out.all_plans_size(), 3);
  EXPECT_EQ(out.all_plans(0).command(), v1::DRIVING_COMMAND_TURN_RIGHT);
  EXPECT_EQ(out.all_plans(2).command(), v1::DRIVING_COMMAND_GO_STRAIGHT);
  EXPECT_EQ(out.all_plans(2).points_size(), 2);
  EXPECT_FALSE(v1::FrameResult().has_plan());
}

TEST(StatusConversionTest, KeepsCodeAndMessage) {
  const absl::Status statuses[] = {
      absl::InvalidArgumentError("cameras[0].data: not a JPEG"),
      absl::NotFoundError("session \"x\" not found"),
      absl::FailedPreconditionError("restart the scene"),
      absl::ResourceExhaustedError("queue full"),
      absl::UnavailableError("shutting down"),
      absl::InternalError("inference failed"),
  };
  for (const absl::Status& s : statuses) {
    const grpc::Status g = ToGrpcStatus(s);
    EXPECT_EQ(static_cast<int>(g.error_code()), static_cast<int>(s.code())) << s;
    EXPECT_EQ(g.error_message(), s.message());
  }
  EXPECT_EQ(static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION),
            static_cast<int>(ToGrpcStatus(statuses[2]).error_code()));
  EXPECT_TRUE(ToGrpcStatus(absl::OkStatus()).ok());
}

TEST(StatusConversionTest, RetryDelayOnlyForResourceExhausted) {
  const v1::Status full = StatusToProto(absl::ResourceExhaustedError("queue full"), 40);
  EXPECT_EQ(full.code(), static_cast<int>(grpc::StatusCode::RESOURCE_EXHAUSTED));
  EXPECT_EQ(full.message(), "queue full");
  EXPECT_EQ(full.retry_delay_ms(), 40);
  const v1::Status bad = StatusToProto(absl::InvalidArgumentError("bad"), 40);
  EXPECT_EQ(bad.code(), static_cast<int>(grpc::StatusCode::INVALID_ARGUMENT));
  EXPECT_EQ(bad.retry_delay_ms(), 0);
  const v1::FrameResult error =
      ErrorResult("s", 77, absl::FailedPreconditionError("restart"), 40);
  EXPECT_EQ(error.session_id(), "s");
  EXPECT_EQ(error.timestamp_us(), 77);
  EXPECT_EQ(error.status().code(), static_cast<int>(grpc::StatusCode::FAILED_PRECONDITION));
  EXPECT_EQ(error.detections_size(), 0);
}

}  // namespace
}  // namespace mambabev::server
