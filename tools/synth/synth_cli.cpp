#include "tools/synth/synth_cli.h"

#include <chrono>
#include <filesystem>
#include <map>

#include "absl/status/statusor.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "base/status_macros.h"
#include "scene/subcommand_flags.h"
#include "tools/scene_cli/exit_codes.h"
#include "tools/synth/synth_scene.h"

namespace mambabev {

namespace {

constexpr char kUsage[] =
    "  mambabev-scene synth --out=DIR --frames=N --seed=S [--scenes=K] [--hz=2]\n"
    "                       [--width=1600 --height=900] [--objects=40]\n"
    "    Renders deterministic synthetic six-camera scenes with ground truth. Without --scenes\n"
    "    DIR is the scene; with --scenes=K it receives K scenes synth-S-000 .. synth-S-<K-1>.\n"
    "    --objects: about how many objects are within 51.2 m of the ego at a time.\n";

constexpr int kMaxScenes = 1000;

struct SynthRequest {
  SynthOptions options;
  std::string out_dir;
  int scenes = 0;  // 0: one scene written to out_dir itself
};

absl::StatusOr<std::map<std::string, std::string>> ParseFlags(
    const std::vector<std::string>& args) {
  MAMBABEV_ASSIGN_OR_RETURN(
      SubcommandFlags flags,
      ParseSubcommandFlags(
          args, {"out", "frames", "seed", "scenes", "hz", "width", "height", "objects"},
          {"out", "frames", "seed"}));
  if (flags.count("width") != flags.count("height")) {
    return absl::InvalidArgumentError("--width and --height must be given together");
  }
  return flags;
}

template <typename T>
absl::Status ParseNumber(const std::map<std::string, std::string>& flags, const std::string& key,
                         const char* what, T* value) {
  const auto it = flags.find(key);
  if (it == flags.end()) return absl::OkStatus();
  bool ok = false;
  if constexpr (std::is_same_v<T, double>) {
    ok = absl::SimpleAtod(it->second, value);
  } else {
    ok = absl::SimpleAtoi(it->second, value);
  }
  if (!ok) {
    return absl::InvalidArgumentError(
        absl::StrCat("--", key, ": expected ", what, ", got \"", it->second, "\""));
  }
  return absl::OkStatus();
}

absl::StatusOr<SynthRequest> ParseRequest(const std::vector<std::string>& args) {
  MAMBABEV_ASSIGN_OR_RETURN(auto flags, ParseFlags(args));
  SynthRequest r;
  r.out_dir = flags["out"];
  SynthOptions& o = r.options;
  MAMBABEV_RETURN_IF_ERROR(ParseNumber(flags, "frames", "an integer", &o.frames));
  MAMBABEV_RETURN_IF_ERROR(ParseNumber(flags, "seed", "an unsigned 64-bit integer", &o.seed));
  MAMBABEV_RETURN_IF_ERROR(ParseNumber(flags, "scenes", "an integer", &r.scenes));
  MAMBABEV_RETURN_IF_ERROR(ParseNumber(flags, "hz", "a number", &o.hz));
  MAMBABEV_RETURN_IF_ERROR(ParseNumber(flags, "width", "an integer", &o.width));
  MAMBABEV_RETURN_IF_ERROR(ParseNumber(flags, "height", "an integer", &o.height));
  MAMBABEV_RETURN_IF_ERROR(ParseNumber(flags, "objects", "an integer", &o.objects));
  if (flags.count("scenes") && (r.scenes < 1 || r.scenes > kMaxScenes)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--scenes: ", r.scenes, " is out of range (expected 1..", kMaxScenes, ")"));
  }
  const absl::Status valid = ValidateSynthOptions(o);
  if (!valid.ok()) return absl::InvalidArgumentError(absl::StrCat("--", valid.message()));
  return r;
}

}  // namespace

const char* SynthUsage() { return kUsage; }

int RunSynthCommand(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  const absl::StatusOr<SynthRequest> request = ParseRequest(args);
  if (!request.ok()) {
    err << "mambabev-scene synth: " << request.status().message() << "\nusage:\n" << kUsage;
    return kSceneExitBadInput;
  }
  const int count = request->scenes == 0 ? 1 : request->scenes;
  for (int k = 0; k < count; ++k) {
    SynthOptions options = request->options;
    options.scene_index = k;
    const std::string name = SyntheticSceneName(options);
    const std::string dir = request->scenes == 0
                                ? request->out_dir
                                : (std::filesystem::path(request->out_dir) / name).string();
    const auto start = std::chrono::steady_clock::now();
    const SynthWorld world = GenerateWorld(options);
    const absl::Status status = WriteSyntheticScene(world, options, dir);
    if (!status.ok()) {
      err << "mambabev-scene synth: " << status.message() << "\n";
      return kSceneExitFailure;
    }
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    out << absl::StrFormat("%s: %d frames, %d objects along the route, %.2f s\n", dir,
                           options.frames, world.objects().size(), seconds);
  }
  return kSceneExitOk;
}

}  // namespace mambabev
