#include "tools/scene_cli/nuscenes_cli.h"

#include <utility>

#include "absl/flags/flag.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "base/command_line.h"
#include "scene/nuscenes_convert.h"
#include "tools/scene_cli/exit_codes.h"
#include "tools/flags/tool_flags.h"

ABSL_FLAG(std::string, dataroot, "",
          "the release's directory (VERSION/*.json tables, samples/CAM_*/ images)");
ABSL_FLAG(std::string, version, "", "the release's version, e.g. v1.0-mini or v1.0-trainval");

namespace mambabev {

namespace {

constexpr char kUsage[] =
    "  mambabev-scene nuscenes --dataroot=DIR --version=v1.0-mini --out=DIR [--scenes=NAME,...]\n"
    "    Converts a nuScenes release (DIR/VERSION/*.json tables, DIR/samples/CAM_*/ images) into\n"
    "    one scene directory per nuScenes scene, OUT/<scene name>, keyframes only, with ground\n"
    "    truth as the devkit derives it. Images are hard-linked (copied across file systems).\n"
    "    --scenes: comma-separated scene names (default: every scene of the release).\n";

const CommandSpec& Spec() {
  static const CommandSpec* const kSpec = new CommandSpec{"mambabev-scene nuscenes",
                                                          kUsage,
                                                          {"dataroot", "version", "out", "scenes"},
                                                          {"dataroot", "version", "out"}};
  return *kSpec;
}

struct NuScenesRequest {
  std::string dataroot;
  std::string version;
  std::string out_dir;
  std::vector<std::string> scenes;  // empty: all
};

// The request from the parsed flags.
absl::StatusOr<NuScenesRequest> RequestFromFlags(const ParsedCommandLine& parsed) {
  NuScenesRequest r;
  r.dataroot = absl::GetFlag(FLAGS_dataroot);
  r.version = absl::GetFlag(FLAGS_version);
  r.out_dir = absl::GetFlag(FLAGS_out);
  if (parsed.given.count("scenes")) {
    const std::string scenes = absl::GetFlag(FLAGS_scenes);
    r.scenes = absl::StrSplit(scenes, ',');
    for (const std::string& name : r.scenes) {
      if (name.empty()) {
        return absl::InvalidArgumentError(
            absl::StrCat("--scenes: empty scene name in \"", scenes, "\""));
      }
    }
  }
  return r;
}

// Ground-truth boxes and bicycle racks over the scene's frames.
std::pair<size_t, size_t> CountLabels(const Scene& scene) {
  size_t boxes = 0, racks = 0;
  for (const Frame& f : scene.frames) {
    if (!f.ground_truth.has_value()) continue;
    boxes += f.ground_truth->boxes.size();
    racks += f.ground_truth->bicycle_racks.size();
  }
  return {boxes, racks};
}

}  // namespace

const char* NuScenesUsage() { return kUsage; }

int RunNuScenesCommand(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  ParsedCommandLine parsed;
  if (const std::optional<int> exit_code =
          HandleCommandLine(Spec(), {args.begin() + 1, args.end()}, out, err, &parsed)) {
    return *exit_code;
  }
  const absl::StatusOr<NuScenesRequest> request = RequestFromFlags(parsed);
  if (!request.ok()) {
    PrintUsageError(Spec(), request.status(), err);
    return kSceneExitBadInput;
  }
  const absl::StatusOr<NuScenesTables> tables =
      LoadNuScenesTables(request->dataroot, request->version);
  if (!tables.ok()) {
    err << "mambabev-scene nuscenes: " << tables.status().message() << "\n";
    return kSceneExitBadInput;
  }
  const absl::StatusOr<std::vector<ConvertedScene>> scenes =
      ConvertNuScenes(*tables, request->dataroot, request->scenes);
  if (!scenes.ok()) {
    err << "mambabev-scene nuscenes: " << scenes.status().message() << "\n";
    return kSceneExitBadInput;
  }
  for (const ConvertedScene& s : *scenes) {
    const absl::Status written = WriteConvertedScene(s, request->out_dir);
    if (!written.ok()) {
      err << "mambabev-scene nuscenes: " << written.message() << "\n";
      return kSceneExitFailure;
    }
    const auto [boxes, racks] = CountLabels(s.scene);
    out << absl::StrFormat("%s/%s: %d frames, %d boxes, %d bicycle racks\n", request->out_dir,
                           s.scene.name, s.scene.frames.size(), boxes, racks);
  }
  return kSceneExitOk;
}

}  // namespace mambabev
