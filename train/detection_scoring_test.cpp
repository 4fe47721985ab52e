#include "train/detection_scoring.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "scene/scene_io.h"
#include "tools/eval/detection_eval.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

using Detections = std::vector<std::vector<std::vector<EgoDetection>>>;

class DetectionScorerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = fs::path(::testing::TempDir()) / ("mambabev_scoring_test_" + std::to_string(getpid()));
    fs::remove_all(root_);
    for (int k = 0; k < 2; ++k) {
      const std::string cmd = std::string(MAMBABEV_SCENE_BINARY) + " synth --out=" +
                              (root_ / ("s" + std::to_string(k))).string() +
                              " --frames=3 --width=64 --height=36 --objects=30 --seed=" +
                              std::to_string(11 + k) + " > /dev/null";
      ASSERT_EQ(std::system(cmd.c_str()), 0) << cmd;
    }
  }
  static void TearDownTestSuite() { fs::remove_all(root_); }

  // The ground truth that the evaluation keeps (boxes with points, within their class's range),
  // as detections of score 1, each moved `towards_ego` metres along the line from its centre
  // to the ego (past the ego if the centre is nearer than that). A box moved towards the ego
  // stays within its range, so every detection keeps its ground-truth box.
  static Detections GroundTruthAsDetections(double towards_ego) {
    const DetectionConfig ranges;
    Detections out;
    for (const char* dir : {"s0", "s1"}) {
      absl::StatusOr<Scene> scene = ReadScene((root_ / dir).string(), {/*check_images=*/false});
      EXPECT_TRUE(scene.ok()) << scene.status();
      out.emplace_back();
      for (const Frame& f : scene->frames) {
        out.back().emplace_back();
        for (const GroundTruthBox& b : f.ground_truth->boxes) {
          if (b.num_lidar_pts + b.num_radar_pts == 0) continue;
          const double distance = std::hypot(b.center_ego[0], b.center_ego[1]);
          EXPECT_GT(distance, 0.0) << "a box centred on the ego";
          if (distance >= ranges.class_range_m[DetectionClassIndex(b.class_name)]) continue;
          const double kept = 1.0 - towards_ego / distance;
          EgoDetection d;
          d.class_name = b.class_name;
          d.center = {b.center_ego[0] * kept, b.center_ego[1] * kept, b.center_ego[2]};
          d.size_wlh = b.size_wlh;
          d.yaw = b.yaw_ego;
          d.velocity = b.velocity_ego;
          d.score = 1.0;
          out.back().back().push_back(d);
        }
      }
    }
    return out;
  }

  static std::unique_ptr<DetectionScorer> Open() {
    absl::StatusOr<std::unique_ptr<DetectionScorer>> s = DetectionScorer::Open({root_.string()});
    EXPECT_TRUE(s.ok()) << s.status();
    return s.ok() ? *std::move(s) : nullptr;
  }

  static fs::path root_;
};

fs::path DetectionScorerTest::root_;

TEST_F(DetectionScorerTest, TheGroundTruthItselfScoresPerfectly) {
  std::unique_ptr<DetectionScorer> scorer = Open();
  ASSERT_NE(scorer, nullptr);
  EXPECT_EQ(scorer->frames_per_scene(), (std::vector<size_t>{3, 3}));
  absl::StatusOr<DetectionScore> score = scorer->Score(GroundTruthAsDetections(0.0));
  ASSERT_TRUE(score.ok()) << score.status();
  EXPECT_EQ(score->frames, 6);
  EXPECT_GT(score->gt_boxes, 20);
  // Every box matched exactly at every threshold: AP 1 per class, every TP error 0 (the
  // synthetic scenes' attributes follow the default rule from the same velocity).
  EXPECT_NEAR(score->mean_ap, 1.0, 1e-9);
  for (int m = 0; m < 5; ++m) EXPECT_NEAR(score->tp_errors[m], 0.0, 1e-9) << m;
  // NDS = (5 mAP + sum of (1 - min(1, error)) over the five TP errors) / 10 = (5 + 5) / 10.
  EXPECT_NEAR(score->nd_score, 1.0, 1e-9);
}

TEST_F(DetectionScorerTest, ShiftedBoxesMatchOnlyAtTheWideThresholds) {
  std::unique_ptr<DetectionScorer> scorer = Open();
  ASSERT_NE(scorer, nullptr);
  absl::StatusOr<DetectionScore> score = scorer->Score(GroundTruthAsDetections(1.5));
  ASSERT_TRUE(score.ok()) << score.status();
  // Every box 1.5 m off: no match at 0.5 and 1 m, all at 2 and 4 m -> AP (0 + 0 + 1 + 1) / 4
  // for every class. The 2 m matches give the TP errors: translation 1.5 m, the rest 0 (same
  // size, yaw and velocity, hence the same attribute).
  EXPECT_NEAR(score->mean_ap, 0.5, 1e-9);
  EXPECT_NEAR(score->tp_errors[0], 1.5, 1e-9);
  for (int m = 1; m < 5; ++m) EXPECT_NEAR(score->tp_errors[m], 0.0, 1e-9) << m;
  // NDS = (5 * 0.5 + (1 - min(1, 1.5)) + 4 * (1 - 0)) / 10 = 6.5 / 10.
  EXPECT_NEAR(score->nd_score, 0.65, 1e-9);
}

TEST_F(DetectionScorerTest, NoDetectionsScoreZero) {
  std::unique_ptr<DetectionScorer> scorer = Open();
  ASSERT_NE(scorer, nullptr);
  absl::StatusOr<DetectionScore> score = scorer->Score(Detections{{{}, {}, {}}, {{}, {}, {}}});
  ASSERT_TRUE(score.ok()) << score.status();
  // AP 0 and every TP error 1 (no class has a match): NDS = (5 * 0 + 5 * (1 - 1)) / 10.
  EXPECT_EQ(score->mean_ap, 0.0);
  for (int m = 0; m < 5; ++m) EXPECT_EQ(score->tp_errors[m], 1.0) << m;
  EXPECT_EQ(score->nd_score, 0.0);
}

TEST_F(DetectionScorerTest, RejectsAWrongShapeOrClass) {
  std::unique_ptr<DetectionScorer> scorer = Open();
  ASSERT_NE(scorer, nullptr);
  absl::StatusOr<DetectionScore> s = scorer->Score(Detections{{{}, {}, {}}});
  EXPECT_EQ(s.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(s.status().message(), "detections for 1 scenes; expected 2");
  s = scorer->Score(Detections{{{}, {}}, {{}, {}, {}}});
  EXPECT_EQ(s.status().message(), "scene 0: detections for 2 frames; expected 3");
  Detections wrong = GroundTruthAsDetections(0.0);
  ASSERT_FALSE(wrong[1][2].empty());
  wrong[1][2][0].class_name = "tram";
  s = scorer->Score(wrong);
  EXPECT_EQ(s.status().message(), "unknown class \"tram\"");
}

}  // namespace
}  // namespace mambabev
