#include "tools/scene_cli/scene_cli.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <sstream>

#include "scene/scene_io.h"
#include "tools/scene_cli/exit_codes.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

struct Result {
  int code;
  std::string out, err;
};

Result RunCli(const std::vector<std::string>& args) {
  std::ostringstream out, err;
  const int code = RunSceneCli(args, out, err);
  return {code, out.str(), err.str()};
}

std::string TempDir(const std::string& name) {
  const fs::path dir = fs::path(::testing::TempDir()) / ("scene_cli_test_" + name);
  fs::remove_all(dir);
  return dir.string();
}

TEST(SceneCliTest, UnknownOrMissingSubcommand) {
  Result r = RunCli({"convert"});
  EXPECT_EQ(r.code, kSceneExitBadInput);
  EXPECT_NE(r.err.find("unknown subcommand \"convert\""), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("mambabev-scene synth --out=DIR"), std::string::npos) << r.err;
  EXPECT_EQ(RunCli({}).code, kSceneExitBadInput);
  r = RunCli({"help"});
  EXPECT_EQ(r.code, kSceneExitOk);
  EXPECT_NE(r.out.find("synth"), std::string::npos);
}

TEST(SceneCliTest, SynthFlagErrorsNameTheFlag) {
  const std::string out = "--out=" + TempDir("never");
  const std::vector<std::pair<std::vector<std::string>, std::string>> cases = {
      {{"synth", "--frames=2", "--seed=1"}, "--out is required"},
      {{"synth", out, "--seed=1"}, "--frames is required"},
      {{"synth", out, "--frames=2"}, "--seed is required"},
      {{"synth", out, "--frames=abc", "--seed=1"}, "--frames: expected an integer, got \"abc\""},
      {{"synth", out, "--frames=0", "--seed=1"}, "--frames: 0 is out of range (expected 1..2000)"},
      {{"synth", out, "--frames=2", "--seed=-3"},
       "--seed: expected an unsigned 64-bit integer, got \"-3\""},
      {{"synth", out, "--frames=2", "--seed=1", "--hz=fast"}, "--hz: expected a number"},
      {{"synth", out, "--frames=2", "--seed=1", "--width=320"},
       "--width and --height must be given together"},
      {{"synth", out, "--frames=2", "--seed=1", "--width=8", "--height=8"},
       "--width: 8 is out of range (expected 16..4096)"},
      {{"synth", out, "--frames=2", "--seed=1", "--objects=900"},
       "--objects: 900 is out of range (expected 0..500)"},
      {{"synth", out, "--frames=2", "--seed=1", "--scenes=0"},
       "--scenes: 0 is out of range (expected 1..1000)"},
      {{"synth", out, "--frames=2", "--seed=1", "--colour=red"}, "unknown flag --colour"},
      // nuscenes's flag: every subcommand takes its own flags only.
      {{"synth", out, "--frames=2", "--seed=1", "--dataroot=x"}, "unknown flag --dataroot"},
      {{"synth", out, "--frames=2", "--frames=3", "--seed=1"}, "--frames given twice"},
      {{"synth", out, "frames=2", "--seed=1"}, "expected --flag=value, got \"frames=2\""},
  };
  for (const auto& [args, message] : cases) {
    const Result r = RunCli(args);
    EXPECT_EQ(r.code, kSceneExitBadInput) << message;
    EXPECT_NE(r.err.find("mambabev-scene synth: " + message), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("usage:"), std::string::npos);
  }
  EXPECT_FALSE(fs::exists(TempDir("never")));
}

TEST(SceneCliTest, SubcommandHelpListsItsFlagsOnly) {
  const Result r = RunCli({"synth", "--help"});
  EXPECT_EQ(r.code, kSceneExitOk);
  EXPECT_EQ(r.out.rfind("usage:\n  mambabev-scene synth --out=DIR", 0), 0u) << r.out;
  EXPECT_NE(r.out.find("\n  --frames: keyframes per scene, 1..2000 (required)\n"),
            std::string::npos)
      << r.out;
  EXPECT_NE(r.out.find("\n  --hz: keyframes per second (default 2)\n"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("--dataroot"), std::string::npos) << r.out;
}

TEST(SceneCliTest, SynthWritesOneSceneOrSeveral) {
  const std::string one = TempDir("one");
  Result r = RunCli({"synth", "--out=" + one, "--frames=2", "--seed=5", "--width=64", "--height=36",
                     "--objects=12"});
  ASSERT_EQ(r.code, kSceneExitOk) << r.err;
  EXPECT_NE(r.out.find(one + ": 2 frames"), std::string::npos) << r.out;
  absl::StatusOr<Scene> scene = ReadScene(one);
  ASSERT_TRUE(scene.ok()) << scene.status();
  EXPECT_EQ(scene->frames.size(), 2u);
  EXPECT_EQ(scene->frames[0].cameras[0].width, 64);

  const std::string many = TempDir("many");
  r = RunCli({"synth", "--out=" + many, "--frames=1", "--seed=5", "--width=64", "--height=36",
              "--objects=12", "--scenes=2", "--hz=4"});
  ASSERT_EQ(r.code, kSceneExitOk) << r.err;
  absl::StatusOr<std::vector<std::string>> dirs = FindSceneDirs({many});
  ASSERT_TRUE(dirs.ok()) << dirs.status();
  ASSERT_EQ(dirs->size(), 2u);
  EXPECT_EQ(fs::path((*dirs)[0]).filename(), "synth-5-000");
  EXPECT_EQ(fs::path((*dirs)[1]).filename(), "synth-5-001");
  // Scene 0 of a multi-scene run is the single scene of the same seed (frame 0 agrees).
  absl::StatusOr<Scene> first = ReadScene((*dirs)[0]);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(first->frames[0].sample_token, scene->frames[0].sample_token);
  EXPECT_EQ(first->frames[0].ego_pose.translation, scene->frames[0].ego_pose.translation);
}

TEST(SceneCliTest, BinaryExitCodes) {
  const std::string bin = MAMBABEV_SCENE_BINARY;
  const std::string dir = TempDir("binary");
  EXPECT_EQ(WEXITSTATUS(std::system((bin + " synth --frames=1 --seed=1 2>/dev/null").c_str())),
            kSceneExitBadInput);
  EXPECT_EQ(WEXITSTATUS(std::system((bin + " synth --out=" + dir +
                                     " --frames=1 --seed=1 --width=32 --height=18 > /dev/null")
                                        .c_str())),
            kSceneExitOk);
  EXPECT_TRUE(fs::exists(fs::path(dir) / "scene.json"));
  // An output path below a regular file cannot be created.
  EXPECT_EQ(WEXITSTATUS(std::system((bin + " synth --out=" + dir + "/scene.json/x" +
                                     " --frames=1 --seed=1 --width=32 --height=18 2>/dev/null")
                                        .c_str())),
            kSceneExitFailure);
}

}  // namespace
}  // namespace mambabev
