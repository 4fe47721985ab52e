// The real network (the `small` and `small-e2e` presets, seeded random weights) end to end through
// gRPC: model loading, preprocessing of six raw camera images, inference and history across two
// frames; forecasts and planned trajectories from the end-to-end heads.
#include <gtest/gtest.h>

#include <thread>

#include "client/scene_stream.h"
#include "server/core/mambabev_inference_model.h"
#include "server/core/model_loader.h"
#include "tests/test_server.h"

namespace mambabev {
namespace {

// A loopback server running `preset` with random weights drawn from seed 7.
std::unique_ptr<server::MambaBevServer> StartServer(const std::string& preset) {
  std::unique_ptr<server::MambaBevServer> srv =
      server::MambaBevServer::Start(testing::LoopbackOptions(6)).value();
  server::ModelLoaderOptions loader;
  loader.preset = preset;
  loader.seed = 7;
  absl::StatusOr<server::LoadedModel> loaded = server::LoadModel(loader);
  EXPECT_TRUE(loaded.ok()) << loaded.status();
  if (!loaded.ok()) return nullptr;
  const ModelConfig config = loaded->config;
  const std::string identity = loaded->weights_identity;
  server::MambaBevModelOptions model_options;
  model_options.intra_op_threads = 2;
  auto model = server::MambaBevInferenceModel::Create(*std::move(loaded), model_options);
  EXPECT_TRUE(model.ok()) << model.status();
  if (!model.ok()) return nullptr;
  const absl::Status attached = srv->AttachModel(*std::move(model), config, identity);
  EXPECT_TRUE(attached.ok()) << attached;
  return attached.ok() ? std::move(srv) : nullptr;
}

TEST(SmallModelTest, StreamsTwoFramesThroughTheRealNetwork) {
  std::unique_ptr<server::MambaBevServer> srv = StartServer("small");
  ASSERT_NE(srv, nullptr);
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(srv->port());
  const v1::ModelInfo info = client->GetModelInfo().value();
  EXPECT_EQ(info.weights_id(), "random-init:seed=7");
  EXPECT_TRUE(info.random_weights());
  EXPECT_EQ(info.num_cameras(), 6);

  client::SceneStream stream(client.get(), "small-scene");
  std::thread writer([&] {
    for (int i = 0; i < 2; ++i) {
      v1::Frame frame = testing::SceneFrame(info, "", i, i == 0);
      frame.mutable_options()->set_max_detections(20);
      frame.mutable_options()->set_want_global(true);
      stream.Send(std::move(frame));
    }
    stream.CloseSend();
  });
  std::vector<v1::FrameResult> results;
  v1::FrameResult r;
  while (stream.Read(&r)) results.push_back(r);
  writer.join();
  const absl::Status finish = stream.Finish();
  EXPECT_TRUE(finish.ok()) << finish;
  ASSERT_EQ(results.size(), 2u);
  for (int i = 0; i < 2; ++i) {
    const v1::FrameResult& res = results[i];
    ASSERT_EQ(res.status().code(), 0) << res.status().message();
    EXPECT_EQ(res.frame_index(), i);
    EXPECT_EQ(res.used_history(), i == 1);
    EXPECT_EQ(res.detections_size(), 20);
    EXPECT_GT(res.timings().inference_us(), 0);
    for (int k = 0; k < res.detections_size(); ++k) {
      const v1::Detection& d = res.detections(k);
      EXPECT_GT(d.score(), 0.0f);
      EXPECT_LT(d.score(), 1.0f);
      if (k > 0) {
        EXPECT_LE(d.score(), res.detections(k - 1).score());
      }
      EXPECT_GE(d.label(), 0);
      EXPECT_LT(d.label(), 10);
      EXPECT_EQ(d.class_name(), info.class_names(d.label()));
      ASSERT_TRUE(d.has_global_box());
      // The ego drives along global x without rotating: global = ego + the ego's position.
      EXPECT_NEAR(d.global_box().center().x() - d.ego_box().center().x(),
                  5.0 * (1.0 + 0.5 * i), 1e-3);
      EXPECT_NEAR(d.global_box().center().y(), d.ego_box().center().y(), 1e-3);
    }
  }

  // This model has no end-to-end heads: asking for forecasts or a plan is refused and changes
  // nothing.
  EXPECT_FALSE(info.has_motion_head() || info.has_planning_head());
  for (const bool forecasts : {true, false}) {
    v1::Frame frame = testing::SceneFrame(info, "small-scene", 2, false);
    frame.mutable_options()->set_want_forecasts(forecasts);
    frame.mutable_options()->set_want_plan(!forecasts);
    const absl::StatusOr<v1::FrameResult> refused = client->Detect(frame);
    EXPECT_EQ(refused.status().code(), absl::StatusCode::kFailedPrecondition);
    EXPECT_EQ(refused.status().message().rfind(forecasts ? "options.want_forecasts: this model has no motion head"
                                                         : "options.want_plan: this model has no planning head",
                                               0),
              0u)
        << refused.status();
  }
  EXPECT_EQ(client->DescribeSession("small-scene")->frames_processed(), 2);
  EXPECT_TRUE(srv->Shutdown(absl::Now() + absl::Seconds(5)));
}

TEST(SmallModelTest, EndToEndPresetServesForecastsAndPlans) {
  std::unique_ptr<server::MambaBevServer> srv = StartServer("small-e2e");
  ASSERT_NE(srv, nullptr);
  std::unique_ptr<client::MambaBevClient> client = testing::ConnectTo(srv->port());
  const v1::ModelInfo info = client->GetModelInfo().value();
  EXPECT_TRUE(info.has_motion_head());
  EXPECT_TRUE(info.has_planning_head());
  EXPECT_EQ(info.motion_modes(), 6);
  EXPECT_EQ(info.future_steps(), 6);
  EXPECT_EQ(info.future_step_us(), 500'000);

  v1::Frame frame = testing::SceneFrame(info, "e2e-scene", 0, true);
  frame.set_command(v1::DRIVING_COMMAND_TURN_LEFT);
  v1::FrameOptions* o = frame.mutable_options();
  o->set_max_detections(5);
  o->set_want_forecasts(true);
  o->set_want_plan(true);
  o->set_want_all_plans(true);
  o->set_want_global(true);
  const absl::StatusOr<v1::FrameResult> result = client->Detect(frame);
  ASSERT_TRUE(result.ok()) << result.status();
  const double ego_x = frame.ego_pose().translation().x();  // the ego drives along global x
  const auto expect_timed = [&](const google::protobuf::RepeatedPtrField<v1::TrajectoryPoint>& points) {
    ASSERT_EQ(points.size(), 6);
    for (int t = 0; t < 6; ++t) {
      EXPECT_EQ(points[t].timestamp_us(), frame.timestamp_us() + (t + 1) * 500'000);
      EXPECT_NEAR(points[t].global_position().x(), points[t].ego_position().x() + ego_x, 1e-3);
      EXPECT_NEAR(points[t].global_position().y(), points[t].ego_position().y(), 1e-3);
    }
  };
  ASSERT_EQ(result->detections_size(), 5);
  for (const v1::Detection& d : result->detections()) {
    ASSERT_EQ(d.forecasts_size(), 6);
    double total = 0.0;
    for (int m = 0; m < 6; ++m) {
      total += d.forecasts(m).probability();
      if (m > 0) {
        EXPECT_LE(d.forecasts(m).probability(), d.forecasts(m - 1).probability());
      }
      expect_timed(d.forecasts(m).points());
    }
    EXPECT_NEAR(total, 1.0, 1e-4);
  }
  ASSERT_TRUE(result->has_plan());
  EXPECT_EQ(result->plan().command(), v1::DRIVING_COMMAND_TURN_LEFT);
  expect_timed(result->plan().points());
  ASSERT_EQ(result->all_plans_size(), 3);
  EXPECT_EQ(result->all_plans(0).command(), v1::DRIVING_COMMAND_TURN_RIGHT);
  EXPECT_EQ(result->all_plans(1).command(), v1::DRIVING_COMMAND_TURN_LEFT);
  EXPECT_EQ(result->all_plans(2).command(), v1::DRIVING_COMMAND_GO_STRAIGHT);
  EXPECT_EQ(result->all_plans(1).SerializeAsString(), result->plan().SerializeAsString());
  EXPECT_NE(result->all_plans(0).SerializeAsString(), result->plan().SerializeAsString());

  // An unspecified command plans straight ahead; without the options nothing extra is returned.
  v1::Frame next = testing::SceneFrame(info, "e2e-scene", 1, false);
  next.mutable_options()->set_want_plan(true);
  const absl::StatusOr<v1::FrameResult> straight = client->Detect(next);
  ASSERT_TRUE(straight.ok()) << straight.status();
  EXPECT_EQ(straight->plan().command(), v1::DRIVING_COMMAND_GO_STRAIGHT);
  EXPECT_EQ(straight->all_plans_size(), 0);
  EXPECT_FALSE(straight->plan().points(0).has_global_position());
  EXPECT_EQ(straight->detections(0).forecasts_size(), 0);
  EXPECT_TRUE(srv->Shutdown(absl::Now() + absl::Seconds(5)));
}

}  // namespace
}  // namespace mambabev
