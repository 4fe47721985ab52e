#include "tools/synth/synth_cli.h"

#include <chrono>
#include <filesystem>

#include "absl/flags/flag.h"
#include "absl/status/statusor.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "base/command_line.h"
#include "tools/scene_cli/exit_codes.h"
#include "tools/flags/tool_flags.h"
#include "tools/synth/synth_scene.h"

ABSL_FLAG(int, frames, mambabev::SynthOptions{}.frames, "keyframes per scene, 1..2000");
ABSL_FLAG(uint64_t, seed, mambabev::SynthOptions{}.seed,
          "the world's seed: the same seed gives the same scenes");
ABSL_FLAG(double, hz, mambabev::SynthOptions{}.hz, "keyframes per second");
ABSL_FLAG(int, width, mambabev::SynthOptions{}.width, "image width, 16..4096 (with --height)");
ABSL_FLAG(int, height, mambabev::SynthOptions{}.height, "image height, 16..4096 (with --width)");
ABSL_FLAG(int, objects, mambabev::SynthOptions{}.objects,
          "about how many objects are within 51.2 m of the ego at a time, 0..500");

namespace mambabev {

namespace {

constexpr char kUsage[] =
    "  mambabev-scene synth --out=DIR --frames=N --seed=S [--scenes=K] [--hz=2]\n"
    "                       [--width=1600 --height=900] [--objects=40]\n"
    "    Renders deterministic synthetic six-camera scenes with ground truth. Without --scenes\n"
    "    DIR is the scene; with --scenes=K it receives K scenes synth-S-000 .. synth-S-<K-1>.\n"
    "    --objects: about how many objects are within 51.2 m of the ego at a time.\n";

const CommandSpec& Spec() {
  static const CommandSpec* const kSpec =
      new CommandSpec{"mambabev-scene synth",
                      kUsage,
                      {"out", "frames", "seed", "scenes", "hz", "width", "height", "objects"},
                      {"out", "frames", "seed"}};
  return *kSpec;
}

constexpr int kMaxScenes = 1000;

struct SynthRequest {
  SynthOptions options;
  std::string out_dir;
  int scenes = 0;  // 0: one scene written to out_dir itself
};

// The request from the parsed flags.
absl::StatusOr<SynthRequest> RequestFromFlags(const ParsedCommandLine& parsed) {
  if (parsed.given.count("width") != parsed.given.count("height")) {
    return absl::InvalidArgumentError("--width and --height must be given together");
  }
  SynthRequest r;
  r.out_dir = absl::GetFlag(FLAGS_out);
  SynthOptions& o = r.options;
  o.frames = absl::GetFlag(FLAGS_frames);
  o.seed = absl::GetFlag(FLAGS_seed);
  o.hz = absl::GetFlag(FLAGS_hz);
  o.width = absl::GetFlag(FLAGS_width);
  o.height = absl::GetFlag(FLAGS_height);
  o.objects = absl::GetFlag(FLAGS_objects);
  if (parsed.given.count("scenes")) {
    const std::string scenes = absl::GetFlag(FLAGS_scenes);
    if (!absl::SimpleAtoi(scenes, &r.scenes)) {
      return InvalidFlagValue("scenes", "an integer", scenes);
    }
    if (r.scenes < 1 || r.scenes > kMaxScenes) {
      return absl::InvalidArgumentError(
          absl::StrCat("--scenes: ", r.scenes, " is out of range (expected 1..", kMaxScenes, ")"));
    }
  }
  const absl::Status valid = ValidateSynthOptions(o);
  if (!valid.ok()) return absl::InvalidArgumentError(absl::StrCat("--", valid.message()));
  return r;
}

}  // namespace

const char* SynthUsage() { return kUsage; }

int RunSynthCommand(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  ParsedCommandLine parsed;
  if (const std::optional<int> exit_code =
          HandleCommandLine(Spec(), {args.begin() + 1, args.end()}, out, err, &parsed)) {
    return *exit_code;
  }
  const absl::StatusOr<SynthRequest> request = RequestFromFlags(parsed);
  if (!request.ok()) {
    PrintUsageError(Spec(), request.status(), err);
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
