// mambabev-scene nuscenes through the binary: the fixture release (scene/nuscenes_fixture.h)
// converted, read back by the scene reader, and evaluated by mambabev-eval with its own ground
// truth as predictions; input and output errors and their exit codes.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "scene/nuscenes_fixture.h"
#include "scene/scene_io.h"
#include "tools/scene_cli/exit_codes.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

std::string ReadFile(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

class NuScenesCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::path(::testing::TempDir()) / "nuscenes_cli_test";
    fs::remove_all(root_);
    fs::create_directories(root_);
    tables_ = NuScenesFixtureTables();
  }

  void WriteRelease() { ASSERT_TRUE(WriteNuScenesFixture(tables_, Dataroot()).ok()); }

  std::string Dataroot() const { return (root_ / "nuscenes").string(); }
  std::string Out() const { return (root_ / "out").string(); }

  // Runs `binary args`; returns the exit code, stdout in out_, stderr in err_.
  int Run(const std::string& binary, const std::string& args) {
    const std::string cmd = binary + " " + args + " >" + (root_ / "stdout").string() + " 2>" +
                            (root_ / "stderr").string();
    const int status = std::system(cmd.c_str());
    out_ = ReadFile(root_ / "stdout");
    err_ = ReadFile(root_ / "stderr");
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }

  int Convert(const std::string& extra = "") {
    return Run(MAMBABEV_SCENE_BINARY, "nuscenes --dataroot=" + Dataroot() +
                                          " --version=v1.0-mini --out=" + Out() + " " + extra);
  }

  fs::path root_;
  std::map<std::string, Json> tables_;
  std::string out_, err_;
};

// Every ground-truth box as a detection, in the nuScenes submission format (unknown velocities
// as 0: a submission has no nulls).
Json SubmissionFromGroundTruth(const std::vector<Scene>& scenes) {
  Json results = Json::object();
  for (const Scene& s : scenes) {
    for (const Frame& f : s.frames) {
      Json boxes = Json::array();
      for (const GroundTruthBox& b : f.ground_truth->boxes) {
        const bool known = !std::isnan(b.velocity_global[0]);
        boxes.push_back(Json{{"sample_token", f.sample_token},
                             {"translation", b.center_global},
                             {"size", b.size_wlh},
                             {"rotation", b.rotation_global},
                             {"velocity", known ? b.velocity_global : Vec2{0.0, 0.0}},
                             {"detection_name", b.class_name},
                             {"detection_score", 0.8},
                             {"attribute_name", b.attribute_name}});
      }
      results[f.sample_token] = boxes;
    }
  }
  return Json{{"meta", {{"use_camera", true}, {"use_lidar", false}}}, {"results", results}};
}

TEST_F(NuScenesCliTest, ConvertedScenesReadBackAndEvaluatePerfectly) {
  WriteRelease();
  ASSERT_EQ(Convert(), kSceneExitOk) << err_;
  EXPECT_NE(out_.find(Out() + "/scene-0001: 5 frames, 12 boxes, 1 bicycle racks"),
            std::string::npos)
      << out_;
  EXPECT_NE(out_.find(Out() + "/scene-0002: 2 frames, 14 boxes, 0 bicycle racks"),
            std::string::npos)
      << out_;
  absl::StatusOr<std::vector<std::string>> dirs = FindSceneDirs({Out()});
  ASSERT_TRUE(dirs.ok()) << dirs.status();
  ASSERT_EQ(dirs->size(), 2u);
  std::vector<Scene> scenes;
  for (const std::string& dir : *dirs) {
    absl::StatusOr<Scene> s = ReadScene(dir);  // images checked too
    ASSERT_TRUE(s.ok()) << s.status();
    scenes.push_back(std::move(*s));
  }
  EXPECT_EQ(scenes[0].frames[2].sample_token, "a2");

  // All 10 classes are present; the bicycle in the rack is filtered from ground truth and
  // predictions alike, so the ground truth as predictions scores mAP 1.
  const fs::path pred = root_ / "pred.json";
  std::ofstream(pred) << SubmissionFromGroundTruth(scenes).dump();
  const fs::path metrics = root_ / "metrics.json";
  ASSERT_EQ(Run(MAMBABEV_EVAL_BINARY, "detection --scenes=" + Out() + " --pred=" + pred.string() +
                                          " --json=" + metrics.string()),
            0)
      << err_;
  const Json m = Json::parse(ReadFile(metrics));
  EXPECT_DOUBLE_EQ(m["mean_ap"].get<double>(), 1.0) << m.dump();
  EXPECT_DOUBLE_EQ(m["label_tp_errors"]["car"]["vel_err"].get<double>(), 0.0);
}

TEST_F(NuScenesCliTest, ConvertsTheNamedScenesOnly) {
  WriteRelease();
  ASSERT_EQ(Convert("--scenes=scene-0002"), kSceneExitOk) << err_;
  EXPECT_TRUE(fs::exists(fs::path(Out()) / "scene-0002" / kSceneManifestName));
  EXPECT_FALSE(fs::exists(fs::path(Out()) / "scene-0001"));

  EXPECT_EQ(Convert("--scenes=scene-0002,scene-0042"), kSceneExitBadInput);
  EXPECT_NE(err_.find("no scene named \"scene-0042\""), std::string::npos) << err_;
  EXPECT_EQ(Convert("--scenes=scene-0002,"), kSceneExitBadInput);
  EXPECT_NE(err_.find("--scenes: empty scene name"), std::string::npos) << err_;
}

TEST_F(NuScenesCliTest, InputErrorsExitWithTwoAndWriteNothing) {
  WriteRelease();
  const fs::path version = fs::path(Dataroot()) / "v1.0-mini";
  fs::remove(version / "ego_pose.json");
  EXPECT_EQ(Convert(), kSceneExitBadInput);
  EXPECT_NE(
      err_.find((version / "ego_pose.json").string() + ": missing nuScenes table \"ego_pose\""),
      std::string::npos)
      << err_;

  (*FixtureRow(tables_, "sample", "b1"))["scene_token"] = "scene-zz";
  WriteRelease();
  EXPECT_EQ(Convert(), kSceneExitBadInput);
  EXPECT_NE(err_.find("sample \"b1\".scene_token: \"scene-zz\""), std::string::npos) << err_;

  SetUp();
  WriteRelease();
  const fs::path image =
      fs::path(Dataroot()) / "samples/CAM_FRONT_LEFT" /
      ("scene-0002__CAM_FRONT_LEFT__" + std::to_string(kFixtureT0Us + 100000000 - 20000) + ".jpg");
  ASSERT_TRUE(fs::remove(image));
  EXPECT_EQ(Convert(), kSceneExitBadInput);
  EXPECT_NE(err_.find(image.string() + ": image of sample_data"), std::string::npos) << err_;
  // scene-0001 converted fine, but nothing is written when any selected scene fails.
  EXPECT_FALSE(fs::exists(Out()));

  EXPECT_EQ(Run(MAMBABEV_SCENE_BINARY, "nuscenes --dataroot=" + Dataroot() + " --out=" + Out()),
            kSceneExitBadInput);
  EXPECT_NE(err_.find("mambabev-scene nuscenes: --version is required"), std::string::npos) << err_;
  EXPECT_NE(err_.find("usage:"), std::string::npos);
  EXPECT_EQ(Convert("--dataroot=again"), kSceneExitBadInput);
  EXPECT_NE(err_.find("--dataroot given twice"), std::string::npos) << err_;
}

TEST_F(NuScenesCliTest, OutputErrorsExitWithOne) {
  WriteRelease();
  std::ofstream(root_ / "file") << "x";
  EXPECT_EQ(Run(MAMBABEV_SCENE_BINARY,
                "nuscenes --dataroot=" + Dataroot() +
                    " --version=v1.0-mini --out=" + (root_ / "file" / "out").string()),
            kSceneExitFailure);
  EXPECT_NE(err_.find("cannot create directory"), std::string::npos) << err_;
}

}  // namespace
}  // namespace mambabev
