#include "client/scene/scene_frames.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>

namespace mambabev::client {
namespace {

const std::string kJpeg("\xFF\xD8\xFF\xE0 jpeg body", 14);
const std::string kPng("\x89PNG\r\n\x1A\n png body", 17);

class SceneFramesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("scene_frames_test_" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir_ / "images");
    Write("images/front.jpg", kJpeg);
    Write("images/back.png", kPng);
    frame_.sample_token = "tok";
    frame_.timestamp_us = 1535000000123456;
    frame_.ego_pose.translation = {600.5, 1600.25, 0.5};
    frame_.ego_pose.rotation = {0.9950042, 0.0, 0.0, 0.0998334};
    frame_.can.velocity_mps = {4.2, 0.1, 0.0};
    frame_.can.acceleration_mps2 = {0.3, -0.2, 0.05};
    frame_.can.yaw_rate_radps = 0.01;
    frame_.command = DrivingCommand::kTurnLeft;
    frame_.cameras.push_back(Camera("CAM_FRONT", "images/front.jpg", 1600, 900, 1.70));
    frame_.cameras.push_back(Camera("CAM_BACK", "images/back.png", 800, 450, -1.0));
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }

  void Write(const std::string& relative, const std::string& bytes) {
    std::ofstream(dir_ / relative, std::ios::binary) << bytes;
  }

  static CameraFrame Camera(const std::string& name, const std::string& image, int w, int h,
                            double x) {
    CameraFrame c;
    c.name = name;
    c.image_path = image;
    c.width = w;
    c.height = h;
    c.intrinsics = {w / 2.0, 0.0, w / 2.0 + 0.5, 0.0, w / 2.0 + 1.0, h / 2.0 - 0.5, 0.0, 0.0, 1.0};
    c.camera_to_ego.translation = {x, 0.02, 1.51};
    c.camera_to_ego.rotation = {0.5, -0.5, 0.5, -0.5};
    return c;
  }

  std::filesystem::path dir_;
  Frame frame_;
};

TEST_F(SceneFramesTest, EveryFieldComesFromTheScene) {
  absl::StatusOr<v1::Frame> wire = SceneFrameToWire(frame_, dir_.string());
  ASSERT_TRUE(wire.ok()) << wire.status();
  EXPECT_EQ(wire->timestamp_us(), frame_.timestamp_us);
  EXPECT_FALSE(wire->start_of_scene());
  EXPECT_TRUE(wire->session_id().empty());
  EXPECT_EQ(wire->ego_pose().translation().x(), 600.5);
  EXPECT_EQ(wire->ego_pose().translation().y(), 1600.25);
  EXPECT_EQ(wire->ego_pose().translation().z(), 0.5);
  EXPECT_EQ(wire->ego_pose().rotation().w(), 0.9950042);
  EXPECT_EQ(wire->ego_pose().rotation().z(), 0.0998334);
  EXPECT_EQ(wire->can().velocity_mps().x(), 4.2);
  EXPECT_EQ(wire->can().velocity_mps().y(), 0.1);
  EXPECT_EQ(wire->can().acceleration_mps2().y(), -0.2);
  EXPECT_EQ(wire->can().acceleration_mps2().z(), 0.05);
  EXPECT_EQ(wire->can().rotation_rate_radps().x(), 0.0);
  EXPECT_EQ(wire->can().rotation_rate_radps().z(), 0.01);
  EXPECT_EQ(wire->command(), v1::DRIVING_COMMAND_TURN_LEFT);
  ASSERT_EQ(wire->cameras_size(), 2);
  for (int j = 0; j < 2; ++j) {
    const v1::Camera& c = wire->cameras(j);
    const CameraFrame& s = frame_.cameras[j];
    EXPECT_EQ(c.name(), s.name);
    EXPECT_EQ(c.width(), s.width);
    EXPECT_EQ(c.height(), s.height);
    ASSERT_EQ(c.intrinsics_size(), 9);
    for (int k = 0; k < 9; ++k) EXPECT_EQ(c.intrinsics(k), s.intrinsics[k]) << k;
    EXPECT_EQ(c.cam_to_ego().translation().x(), s.camera_to_ego.translation[0]);
    EXPECT_EQ(c.cam_to_ego().translation().y(), 0.02);
    EXPECT_EQ(c.cam_to_ego().translation().z(), 1.51);
    EXPECT_EQ(c.cam_to_ego().rotation().w(), 0.5);
    EXPECT_EQ(c.cam_to_ego().rotation().x(), -0.5);
    EXPECT_EQ(c.cam_to_ego().rotation().y(), 0.5);
    EXPECT_EQ(c.cam_to_ego().rotation().z(), -0.5);
  }
  EXPECT_EQ(wire->cameras(0).encoding(), v1::IMAGE_ENCODING_JPEG);
  EXPECT_EQ(wire->cameras(0).data(), kJpeg);
  EXPECT_EQ(wire->cameras(1).encoding(), v1::IMAGE_ENCODING_PNG);
  EXPECT_EQ(wire->cameras(1).data(), kPng);
}

// The mapping stated in docs/scene_format.md and the proto: the scene file's number + 1.
TEST_F(SceneFramesTest, CommandsMapOntoTheWireEnum) {
  struct Case {
    int scene_value;
    v1::DrivingCommand wire;
    int wire_value;
  };
  const Case cases[] = {{0, v1::DRIVING_COMMAND_TURN_RIGHT, 1},
                        {1, v1::DRIVING_COMMAND_TURN_LEFT, 2},
                        {2, v1::DRIVING_COMMAND_GO_STRAIGHT, 3}};
  for (const Case& c : cases) {
    frame_.command = static_cast<DrivingCommand>(c.scene_value);
    const v1::DrivingCommand sent = SceneFrameToWire(frame_, dir_.string())->command();
    EXPECT_EQ(sent, c.wire) << "scene command " << c.scene_value;
    EXPECT_EQ(static_cast<int>(sent), c.wire_value) << "scene command " << c.scene_value;
  }
  EXPECT_EQ(static_cast<int>(DrivingCommand::kTurnRight), 0);
  EXPECT_EQ(static_cast<int>(DrivingCommand::kTurnLeft), 1);
  EXPECT_EQ(static_cast<int>(DrivingCommand::kGoStraight), 2);
}

TEST_F(SceneFramesTest, MissingOrUnknownImagesAreErrors) {
  frame_.cameras[1].image_path = "images/none.jpg";
  EXPECT_EQ(SceneFrameToWire(frame_, dir_.string()).status().code(), absl::StatusCode::kNotFound);
  Write("images/text.jpg", "not an image");
  frame_.cameras[1].image_path = "images/text.jpg";
  const absl::Status status = SceneFrameToWire(frame_, dir_.string()).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("text.jpg"), std::string::npos) << status;
}

TEST(EncodingFromSignatureTest, ReadsTheFirstBytes) {
  EXPECT_EQ(EncodingFromSignature(kJpeg), v1::IMAGE_ENCODING_JPEG);
  EXPECT_EQ(EncodingFromSignature(kPng), v1::IMAGE_ENCODING_PNG);
  EXPECT_EQ(EncodingFromSignature("\xFF\xD8"), v1::IMAGE_ENCODING_UNSPECIFIED);
  EXPECT_EQ(EncodingFromSignature(""), v1::IMAGE_ENCODING_UNSPECIFIED);
}

TEST(SessionIdFromNameTest, KeepsValidCharactersOnly) {
  EXPECT_EQ(SessionIdFromName("synth-1-000"), "synth-1-000");
  EXPECT_EQ(SessionIdFromName("scene 0103/a"), "scene_0103_a");
  EXPECT_EQ(SessionIdFromName(""), "scene");
  EXPECT_EQ(SessionIdFromName(std::string(200, 'a')).size(), 128u);
}

}  // namespace
}  // namespace mambabev::client
