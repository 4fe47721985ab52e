#include "client/mcap/scene_recorder.h"

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>

#include <nlohmann/json.hpp>

#include "absl/strings/escaping.h"

namespace mambabev::client {
namespace {

// The messages the independent reader (@mcap/core) finds in `path`, by topic, in log-time order,
// their JSON parsed; and the schema name of each topic.
struct ReadBack {
  std::map<std::string, std::vector<nlohmann::json>> messages;
  std::map<std::string, std::string> schemas;
};

ReadBack Read(const std::string& path) {
  FILE* pipe = popen((std::string("node ") + MAMBABEV_SOURCE_DIR + "/tests/mcap/read_mcap.mjs " +
                      path + " 2>&1").c_str(), "r");
  std::string out;
  char buffer[4096];
  size_t n = 0;
  while ((n = fread(buffer, 1, sizeof(buffer), pipe)) > 0) out.append(buffer, n);
  const int status = pclose(pipe);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << out;
  ReadBack back;
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) return back;
  const nlohmann::json file = nlohmann::json::parse(out);
  std::map<int, std::string> topics, schema_names;
  for (const auto& s : file["schemas"]) schema_names[s["id"]] = s["name"];
  for (const auto& c : file["channels"]) {
    topics[c["id"]] = c["topic"];
    back.schemas[c["topic"]] = schema_names[c["schemaId"]];
  }
  for (const auto& m : file["messages"]) {
    back.messages[topics[m["channelId"]]].push_back(nlohmann::json::parse(m["data"].get<std::string>()));
  }
  return back;
}

v1::Frame MakeFrame(int index) {
  v1::Frame frame;
  frame.set_session_id("scene-1");
  frame.set_timestamp_us(1'700'000'000'000'000 + index * 500'000);
  frame.mutable_ego_pose()->mutable_translation()->set_x(100.0 + index);
  frame.mutable_ego_pose()->mutable_rotation()->set_w(1.0);
  for (const char* name : {"CAM_FRONT", "CAM_BACK"}) {
    v1::Camera* camera = frame.add_cameras();
    camera->set_name(name);
    camera->set_encoding(v1::IMAGE_ENCODING_JPEG);
    camera->set_data(std::string("\xFF\xD8 jpeg bytes of ", 16) + name + std::to_string(index));
    camera->set_width(1600);
    camera->set_height(900);
    for (double k : {1266.4, 0.0, 816.3, 0.0, 1266.4, 491.5, 0.0, 0.0, 1.0}) camera->add_intrinsics(k);
    camera->mutable_cam_to_ego()->mutable_translation()->set_z(1.5);
    camera->mutable_cam_to_ego()->mutable_rotation()->set_w(1.0);
  }
  return frame;
}

v1::FrameResult MakeResult(const v1::Frame& frame, int detections) {
  v1::FrameResult result;
  result.set_session_id(frame.session_id());
  result.set_timestamp_us(frame.timestamp_us());
  for (int i = 0; i < detections; ++i) {
    v1::Detection* d = result.add_detections();
    d->set_label(i);
    d->set_class_name(i == 0 ? "car" : "pedestrian");
    d->set_score(0.9f - 0.1f * i);
    v1::Box3d* b = d->mutable_ego_box();
    b->mutable_center()->set_x(10.0 + i);
    b->mutable_center()->set_y(-2.0);
    b->mutable_center()->set_z(0.8);
    b->set_length(4.5);
    b->set_width(1.9);
    b->set_height(1.6);
    b->set_yaw(M_PI / 2);
    b->mutable_velocity()->set_x(3.0);
    b->mutable_velocity()->set_y(4.0);
  }
  return result;
}

TEST(SceneRecorderTest, ARecordingHoldsTheCamerasTheEgoAndEveryDetectionInFoxglovesSchemas) {
  char pattern[] = "/tmp/mambabev-recorder-XXXXXX";
  ASSERT_NE(mkdtemp(pattern), nullptr);
  const std::string path = std::string(pattern) + "/scene.mcap";
  SceneRecorder recorder;
  ASSERT_TRUE(recorder.Open(path)) << recorder.error();
  constexpr int kFrames = 3;
  for (int i = 0; i < kFrames; ++i) {
    const v1::Frame frame = MakeFrame(i);
    ASSERT_TRUE(recorder.RecordFrame(frame));
    ASSERT_TRUE(recorder.RecordResult(MakeResult(frame, i + 1)));
  }
  v1::FrameResult refused = MakeResult(MakeFrame(kFrames), 2);
  refused.mutable_status()->set_code(8);
  ASSERT_TRUE(recorder.RecordResult(refused));  // records nothing
  ASSERT_TRUE(recorder.Close()) << recorder.error();

  const ReadBack back = Read(path);
  EXPECT_EQ(back.schemas.at("/tf"), "foxglove.FrameTransform");
  EXPECT_EQ(back.schemas.at("/CAM_FRONT/image"), "foxglove.CompressedImage");
  EXPECT_EQ(back.schemas.at("/CAM_BACK/calibration"), "foxglove.CameraCalibration");
  EXPECT_EQ(back.schemas.at("/detections"), "foxglove.SceneUpdate");

  // Per frame: world -> ego and ego -> each camera.
  const auto& tf = back.messages.at("/tf");
  ASSERT_EQ(tf.size(), 3u * kFrames);
  EXPECT_EQ(tf[3]["parent_frame_id"], "world");
  EXPECT_EQ(tf[3]["child_frame_id"], "ego");
  EXPECT_DOUBLE_EQ(tf[3]["translation"]["x"].get<double>(), 101.0);
  EXPECT_EQ(tf[3]["timestamp"]["sec"], 1'700'000'000);
  EXPECT_EQ(tf[3]["timestamp"]["nsec"], 500'000'000);
  EXPECT_EQ(tf[4]["child_frame_id"], "CAM_FRONT");
  EXPECT_DOUBLE_EQ(tf[4]["translation"]["z"].get<double>(), 1.5);

  // The images exactly as sent.
  const auto& images = back.messages.at("/CAM_BACK/image");
  ASSERT_EQ(images.size(), static_cast<size_t>(kFrames));
  std::string bytes;
  ASSERT_TRUE(absl::Base64Unescape(images[2]["data"].get<std::string>(), &bytes));
  EXPECT_EQ(bytes, MakeFrame(2).cameras(1).data());
  EXPECT_EQ(images[2]["format"], "jpeg");
  EXPECT_EQ(images[2]["frame_id"], "CAM_BACK");
  const auto& calibration = back.messages.at("/CAM_FRONT/calibration").front();
  EXPECT_EQ(calibration["width"], 1600);
  EXPECT_DOUBLE_EQ(calibration["K"][2].get<double>(), 816.3);
  EXPECT_DOUBLE_EQ(calibration["P"][6].get<double>(), 491.5);

  // One update per OK result: it deletes the last one's entities, then one entity per detection
  // and the ego.
  const auto& updates = back.messages.at("/detections");
  ASSERT_EQ(updates.size(), static_cast<size_t>(kFrames));
  const nlohmann::json& last = updates.back();
  EXPECT_EQ(last["deletions"][0]["type"], 1);
  ASSERT_EQ(last["entities"].size(), 3u + 1u);
  const nlohmann::json& car = last["entities"][0];
  EXPECT_EQ(car["frame_id"], "ego");
  EXPECT_EQ(car["metadata"][0]["value"], "car");
  const nlohmann::json& cube = car["cubes"][0];
  EXPECT_DOUBLE_EQ(cube["pose"]["position"]["x"].get<double>(), 10.0);
  EXPECT_DOUBLE_EQ(cube["size"]["x"].get<double>(), 4.5);  // length along the heading
  EXPECT_NEAR(cube["pose"]["orientation"]["z"].get<double>(), std::sin(M_PI / 4), 1e-12);
  EXPECT_DOUBLE_EQ(car["arrows"][0]["shaft_length"].get<double>(), 5.0);  // |(3, 4)| m/s
  EXPECT_EQ(last["entities"][3]["id"], "ego");
  std::system(("rm -rf " + std::string(pattern)).c_str());
}

}  // namespace
}  // namespace mambabev::client
