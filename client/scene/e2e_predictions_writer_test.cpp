#include "client/scene/e2e_predictions_writer.h"

#include <gtest/gtest.h>

#include "tools/eval/e2e_predictions.h"

namespace mambabev::client {
namespace {

v1::FrameResult ResultWithForecastAndPlan() {
  v1::FrameResult r;
  v1::Detection* car = r.add_detections();
  car->set_class_name("car");
  car->set_score(0.8f);
  car->mutable_ego_box()->mutable_center()->set_x(10.0);
  car->mutable_ego_box()->set_width(1.9);
  car->mutable_ego_box()->set_length(4.5);
  car->mutable_ego_box()->set_height(1.6);
  for (int m = 0; m < 2; ++m) {
    v1::Forecast* f = car->add_forecasts();
    f->set_probability(m == 0 ? 0.6f : 0.4f);
    for (int t = 1; t <= kFutureSteps; ++t) {
      v1::TrajectoryPoint* p = f->add_points();
      p->mutable_ego_position()->set_x(10.0 + t);
      p->mutable_ego_position()->set_y(m * t);
    }
  }
  r.add_detections()->set_class_name("barrier");  // no forecasts: not an agent
  for (int t = 1; t <= kFutureSteps; ++t) {
    r.mutable_plan()->add_points()->mutable_ego_position()->set_x(2.0 * t);
  }
  return r;
}

TEST(E2ePredictionsBuilderTest, TheEvaluatorReadsAgentsModesAndPlan) {
  E2ePredictionsBuilder builder;
  builder.Add("sample-a", ResultWithForecastAndPlan());
  builder.Add("sample-b", v1::FrameResult());
  const Json doc = builder.ToJson();
  absl::StatusOr<E2ePredictions> parsed = ParseE2ePredictions(doc, "e2e.json", {true, true});
  ASSERT_FALSE(parsed.ok());  // sample-b has no plan, which the planning metrics require
  parsed = ParseE2ePredictions(doc, "e2e.json", {true, false});
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  ASSERT_EQ(parsed->results.size(), 2u);
  EXPECT_EQ(parsed->results[0].first, "sample-a");
  const E2eSamplePrediction& a = parsed->results[0].second;
  ASSERT_EQ(a.agents.size(), 1u);
  EXPECT_DOUBLE_EQ(a.agents[0].center_ego[0], 10.0);
  EXPECT_DOUBLE_EQ(a.agents[0].size_wlh[1], 4.5);
  ASSERT_EQ(a.agents[0].modes.size(), 2u);
  EXPECT_DOUBLE_EQ(a.agents[0].modes[1][5][1], 6.0);
  EXPECT_NEAR(a.agents[0].mode_scores[0], 0.6, 1e-6);
  ASSERT_TRUE(a.ego_plan.has_value());
  EXPECT_DOUBLE_EQ((*a.ego_plan)[2][0], 6.0);
  EXPECT_TRUE(parsed->results[1].second.agents.empty());
}

}  // namespace
}  // namespace mambabev::client
