// End to end: scene directories written with the scene writer, predictions written as files,
// the real mambabev-eval binary run on them (exit codes, printed tables, JSON keys, plots).
#include "tools/eval/eval_cli.h"

#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "scene/scene_io.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

std::string ReadFile(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

GroundTruthBox MakeBox(const Pose& ego, const std::string& cls, double x, double y,
                       const std::string& attribute) {
  GroundTruthBox b;
  b.class_name = cls;
  b.instance_id = cls;
  b.center_ego = {x, y, 0.5};
  b.center_global = TransformPoint(ego, b.center_ego);
  b.size_wlh = {1.0, 2.0, 1.5};
  b.yaw_ego = 0.0;
  b.rotation_global = ego.rotation;
  b.velocity_ego = {0.0, 0.0};
  b.velocity_global = {0.0, 0.0};
  b.attribute_name = attribute;
  b.num_lidar_pts = 3;
  b.num_radar_pts = 0;
  FutureTrajectory f;
  for (int t = 0; t < kFutureSteps; ++t) {
    f.xy[t] = {x + 0.5 * (t + 1), y};
    f.valid[t] = true;
  }
  b.future = f;
  return b;
}

Scene MakeScene(const std::string& name, int frames) {
  Scene s;
  s.name = name;
  s.cameras = {"CAM_FRONT"};
  for (int i = 0; i < frames; ++i) {
    Frame f;
    f.sample_token = name + "-" + std::to_string(i);
    f.timestamp_us = 500000 * (i + 1);
    f.ego_pose.translation = {300.0 + 2.0 * i, 600.0, 0.0};
    f.ego_pose.rotation = YawToQuaternion(0.5);
    CameraFrame cam;
    cam.name = "CAM_FRONT";
    cam.image_path = "images/" + std::to_string(i) + ".jpg";
    cam.width = 32;
    cam.height = 16;
    cam.intrinsics = {20, 0, 16, 0, 20, 8, 0, 0, 1};
    f.cameras = {cam};
    GroundTruth gt;
    gt.boxes = {MakeBox(f.ego_pose, "car", 12, 3, "vehicle.parked"),
                MakeBox(f.ego_pose, "pedestrian", 6, -4, "pedestrian.moving"),
                MakeBox(f.ego_pose, "barrier", 8, 8, "")};
    FutureTrajectory ego;
    for (int t = 0; t < kFutureSteps; ++t) {
      ego.xy[t] = {2.0 * (t + 1), 0.0};
      ego.valid[t] = true;
    }
    gt.ego_future = ego;
    f.ground_truth = gt;
    s.frames.push_back(f);
  }
  return s;
}

class EvalCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::path(::testing::TempDir()) / "eval_cli_test";
    fs::remove_all(root_);
    scenes_ = {MakeScene("alpha", 2), MakeScene("beta", 1)};
    for (const Scene& s : scenes_)
      ASSERT_TRUE(WriteScene(s, (root_ / "scenes" / s.name).string()).ok());
  }

  // Perfect detections, in the nuScenes submission format.
  Json PerfectSubmission() const {
    Json results = Json::object();
    for (const Scene& s : scenes_) {
      for (const Frame& f : s.frames) {
        Json boxes = Json::array();
        for (const GroundTruthBox& b : f.ground_truth->boxes) {
          boxes.push_back(Json{{"sample_token", f.sample_token},
                               {"translation", b.center_global},
                               {"size", b.size_wlh},
                               {"rotation", b.rotation_global},
                               {"velocity", b.velocity_global},
                               {"detection_name", b.class_name},
                               {"detection_score", 0.8},
                               {"attribute_name", b.attribute_name}});
        }
        results[f.sample_token] = boxes;
      }
    }
    return Json{{"meta", {{"use_camera", true}, {"use_lidar", false}}}, {"results", results}};
  }

  // Agents and plans equal to the ground truth.
  Json PerfectE2e() const {
    Json results = Json::object();
    for (const Scene& s : scenes_) {
      for (const Frame& f : s.frames) {
        Json agents = Json::array();
        for (const GroundTruthBox& b : f.ground_truth->boxes) {
          Json mode = Json::array();
          for (const Vec2& p : b.future->xy) mode.push_back(p);
          agents.push_back(Json{{"class_name", b.class_name},
                                {"score", 0.9},
                                {"center_ego", b.center_ego},
                                {"size_wlh", b.size_wlh},
                                {"yaw_ego", b.yaw_ego},
                                {"modes", Json::array({mode})},
                                {"mode_scores", {1.0}}});
        }
        Json plan = Json::array();
        for (const Vec2& p : f.ground_truth->ego_future->xy) plan.push_back(p);
        results[f.sample_token] = Json{{"agents", agents}, {"ego_plan", plan}};
      }
    }
    return Json{
        {"format", "mambabev.e2e_predictions"}, {"format_version", 1}, {"results", results}};
  }

  std::string Write(const std::string& name, const Json& doc) const {
    const fs::path p = root_ / name;
    std::ofstream(p) << doc.dump();
    return p.string();
  }

  // Runs the binary; returns its exit code, stdout in out_, stderr in err_.
  int Run(const std::string& args) {
    const std::string cmd = std::string(MAMBABEV_EVAL_BINARY) + " " + args + " >" +
                            (root_ / "stdout").string() + " 2>" + (root_ / "stderr").string();
    const int status = std::system(cmd.c_str());
    out_ = ReadFile(root_ / "stdout");
    err_ = ReadFile(root_ / "stderr");
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }

  std::string Scenes() const { return "--scenes=" + (root_ / "scenes").string(); }

  fs::path root_;
  std::vector<Scene> scenes_;
  std::string out_, err_;
};

TEST_F(EvalCliTest, DetectionWritesSummaryJsonAndPlots) {
  const std::string pred = Write("pred.json", PerfectSubmission());
  const std::string json = (root_ / "metrics_summary.json").string();
  ASSERT_EQ(Run("detection " + Scenes() + " --pred=" + pred + " --json=" + json +
                " --plots=" + (root_ / "plots").string()),
            0)
      << err_;
  EXPECT_NE(out_.find("NDS: "), std::string::npos);
  EXPECT_NE(out_.find("Per-class results:"), std::string::npos);
  EXPECT_NE(err_.find("warning: class truck has no ground truth"), std::string::npos) << err_;
  const Json m = Json::parse(ReadFile(json));
  for (const char* key : {"nd_score", "mean_ap", "tp_errors", "tp_scores", "label_aps",
                          "label_tp_errors", "mean_dist_aps", "eval_time", "cfg"}) {
    EXPECT_TRUE(m.contains(key)) << key;
  }
  for (const char* key : {"trans_err", "scale_err", "orient_err", "vel_err", "attr_err"}) {
    EXPECT_TRUE(m["tp_errors"].contains(key)) << key;
  }
  EXPECT_DOUBLE_EQ(m["label_aps"]["car"]["0.5"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(m["label_aps"]["pedestrian"]["4.0"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(m["mean_dist_aps"]["truck"].get<double>(), 0.0);
  // 3 of 10 classes present and perfect.
  EXPECT_NEAR(m["mean_ap"].get<double>(), 0.3, 1e-12);
  EXPECT_TRUE(m["label_tp_errors"]["barrier"]["vel_err"].is_null());
  EXPECT_DOUBLE_EQ(m["label_tp_errors"]["car"]["trans_err"].get<double>(), 0.0);
  const std::string png = ReadFile(root_ / "plots" / "car_pr.png");
  ASSERT_GT(png.size(), 8u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
}

TEST_F(EvalCliTest, DetectionInputErrorsExitWithTwo) {
  Json sub = PerfectSubmission();
  sub["results"].erase("beta-0");
  EXPECT_EQ(Run("detection " + Scenes() + " --pred=" + Write("missing.json", sub)), 2);
  EXPECT_NE(err_.find("1 samples of the scenes are missing"), std::string::npos) << err_;
  EXPECT_NE(err_.find("\"beta-0\""), std::string::npos) << err_;

  sub = PerfectSubmission();
  sub["results"]["alpha-1"][2]["detection_name"] = "tram";
  EXPECT_EQ(Run("detection " + Scenes() + " --pred=" + Write("class.json", sub)), 2);
  EXPECT_NE(err_.find("results[\"alpha-1\"][2].detection_name: unknown detection_name \"tram\""),
            std::string::npos)
      << err_;

  EXPECT_EQ(Run("detection " + Scenes() + " --pred=" + (root_ / "absent.json").string()), 2);
  EXPECT_NE(err_.find("cannot open file"), std::string::npos);
  EXPECT_EQ(Run("detection --pred=x.json"), 2);
  EXPECT_NE(err_.find("--scenes is required"), std::string::npos);
  EXPECT_EQ(Run("detection " + Scenes() + " --pred=x.json --frobnicate=1"), 2);
  EXPECT_EQ(Run("tracking"), 2);
}

TEST_F(EvalCliTest, MotionAndPlanningOnPerfectPredictions) {
  const std::string pred = Write("e2e.json", PerfectE2e());
  const std::string json = (root_ / "motion.json").string();
  ASSERT_EQ(Run("motion " + Scenes() + " --pred=" + pred + " --json=" + json), 0) << err_;
  Json m = Json::parse(ReadFile(json));
  EXPECT_DOUBLE_EQ(m["vehicle"]["min_ade"].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(m["vehicle"]["epa"].get<double>(), 1.0);
  EXPECT_EQ(m["pedestrian"]["num_gt"].get<int>(), 3);
  EXPECT_DOUBLE_EQ(m["pedestrian"]["miss_rate"].get<double>(), 0.0);

  const std::string pjson = (root_ / "planning.json").string();
  ASSERT_EQ(Run("planning " + Scenes() + " --pred=" + pred + " --json=" + pjson), 0) << err_;
  m = Json::parse(ReadFile(pjson));
  EXPECT_DOUBLE_EQ(m["l2_m"]["3s"].get<double>(), 0.0);
  EXPECT_DOUBLE_EQ(m["collision_rate"]["1s"].get<double>(), 0.0);
  EXPECT_EQ(m["num_evaluated"].get<int>(), 3);
  EXPECT_NE(out_.find("L2 (m)"), std::string::npos);

  Json bad = PerfectE2e();
  bad["results"]["alpha-0"]["ego_plan"][5] = {1.0};
  EXPECT_EQ(Run("planning " + Scenes() + " --pred=" + Write("bad.json", bad)), 2);
  EXPECT_NE(err_.find("results[\"alpha-0\"].ego_plan: expected 6x2 numbers"), std::string::npos)
      << err_;
}

TEST_F(EvalCliTest, VelocityFloorCountsTheEvaluatedBoxesAndNeedsTrain) {
  // Every box stands still: no class has a moving training box, every guess is 0 and exact.
  ASSERT_EQ(Run("velocity_floor --train=" + (root_ / "scenes").string() + " " + Scenes()), 0) << err_;
  EXPECT_NE(out_.find("car                      0.000 (     0)                        0.000 (     3)"),
            std::string::npos)
      << out_;
  EXPECT_EQ(Run("velocity_floor " + Scenes()), 2);
  EXPECT_NE(err_.find("--train"), std::string::npos) << err_;
  EXPECT_EQ(Run("velocity_floor --train=x " + Scenes() + " --pred=y.json"), 2);
  EXPECT_NE(err_.find("mambabev-eval velocity_floor: unknown flag --pred"), std::string::npos)
      << err_;
}

TEST_F(EvalCliTest, EachCommandTakesItsOwnFlagsOnce) {
  const std::string pred = "--pred=" + Write("e2e.json", PerfectE2e());
  EXPECT_EQ(Run("motion " + Scenes() + " " + pred + " --plots=" + (root_ / "plots").string()), 2);
  EXPECT_NE(err_.find("mambabev-eval motion: unknown flag --plots"), std::string::npos) << err_;
  EXPECT_EQ(Run("planning " + Scenes() + " " + Scenes() + " " + pred), 2);
  EXPECT_NE(err_.find("mambabev-eval planning: --scenes given twice"), std::string::npos) << err_;
  EXPECT_EQ(Run("planning --help"), 0);
  EXPECT_NE(out_.find("\n  --pred: "), std::string::npos) << out_;
  EXPECT_EQ(out_.find("--plots"), std::string::npos) << out_;
}

TEST(EvalCliInProcessTest, HelpAndUsage) {
  std::ostringstream out, err;
  EXPECT_EQ(RunEvalCli({"--help"}, out, err), kEvalExitOk);
  EXPECT_NE(out.str().find("mambabev-eval detection"), std::string::npos);
  EXPECT_EQ(RunEvalCli({}, out, err), kEvalExitBadInput);
}

}  // namespace
}  // namespace mambabev
