#include "server/core/server_core.h"

#include <gtest/gtest.h>

#include "absl/synchronization/notification.h"

#include "server/core/testing/fake_model.h"
#include "server/core/testing/test_frames.h"

namespace mambabev::server {
namespace {

TEST(ServerCoreTest, WiresComponentsFromTheModelConfig) {
  ModelConfig config = Preset("small");
  config.num_cameras = 1;
  config.content_width = testing::kTestImageWidth;
  config.content_height = testing::kTestImageHeight;
  config.image_width = 32;
  config.image_height = 32;
  ServerCoreOptions options;
  options.sessions.reap_interval_us = 0;
  auto fake = [&] {
    return std::make_unique<FakeModel>(FakeModelOptions{config.bev_h * config.bev_w, config.embed_dims, 0});
  };
  EXPECT_EQ(ServerCore::CreateWithModel(options, config, "id", fake()).status().message(),
            "camera_names must name the model's 1 cameras; has 6");

  options.frames.camera_names = {"CAM_FRONT"};
  auto core = ServerCore::CreateWithModel(options, config, "random-init:seed=1", fake()).value();
  EXPECT_EQ(core->model_info().weights_identity, "random-init:seed=1");
  EXPECT_EQ(core->model_info().camera_names, std::vector<std::string>{"CAM_FRONT"});
  EXPECT_EQ(core->sessions().options().bev_elements, 20 * 20 * 64);

  absl::Notification done;
  absl::StatusOr<FrameResult> result;
  FrameRequest frame = testing::TestFrame("s", 1, true);
  frame.options.max_detections = 101;  // over the small preset's 100
  EXPECT_EQ(core->batcher().Submit(frame, [](absl::StatusOr<FrameResult>) {}).code(),
            absl::StatusCode::kInvalidArgument);
  frame.options.max_detections = 1;
  ASSERT_TRUE(core->batcher()
                  .Submit(frame,
                          [&](absl::StatusOr<FrameResult> r) {
                            result = std::move(r);
                            done.Notify();
                          })
                  .ok());
  done.WaitForNotification();
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->detections.size(), 1u);
  EXPECT_EQ(core->sessions().Describe("", "s")->state_bytes, 20 * 20 * 64 * 4);
}

}  // namespace
}  // namespace mambabev::server
