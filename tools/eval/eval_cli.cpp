#include "tools/eval/eval_cli.h"

#include <fstream>
#include <map>

#include "absl/flags/flag.h"
#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "base/command_line.h"
#include "base/status_macros.h"
#include "scene/scene_io.h"
#include "tools/eval/detection_input.h"
#include "tools/eval/detection_report.h"
#include "tools/eval/e2e_predictions.h"
#include "tools/eval/motion_eval.h"
#include "tools/eval/planning_eval.h"
#include "tools/eval/velocity_floor.h"
#include "tools/flags/tool_flags.h"

ABSL_FLAG(
    std::string, pred, "",
    "the predictions: a nuScenes submission (detection) or E2E predictions (motion, planning)");
ABSL_FLAG(std::string, json, "", "also write the metrics to this JSON file");
ABSL_FLAG(std::string, plots, "",
          "also write one precision-recall PNG per class to this directory");
ABSL_FLAG(std::string, train, "",
          "the scenes whose moving boxes give each class's mean speed, as --scenes");

namespace mambabev {
namespace {

static_assert(kEvalExitBadInput == kExitUsageError);

constexpr char kDetectionUsage[] =
    "  mambabev-eval detection --scenes=DIR[,DIR...] --pred=SUBMISSION.json [--json=OUT]"
    " [--plots=DIR]\n";
constexpr char kMotionUsage[] =
    "  mambabev-eval motion    --scenes=DIR[,DIR...] --pred=E2E.json [--json=OUT]\n";
constexpr char kPlanningUsage[] =
    "  mambabev-eval planning  --scenes=DIR[,DIR...] --pred=E2E.json [--json=OUT]\n";
constexpr char kVelocityFloorUsage[] =
    "  mambabev-eval velocity_floor --train=DIR[,DIR...] --scenes=DIR[,DIR...]\n"
    "    The velocity error on --scenes of guessing each box's speed as its class's mean over the\n"
    "    moving boxes of --train: what one frame's appearance gives "
    "(tools/eval/velocity_floor.h).\n";
constexpr char kNotes[] =
    "Each --scenes (and --train) entry is a scene directory or a directory holding scene "
    "directories.\n"
    "Exit codes: 0 ok, 1 an output could not be written, 2 usage error or invalid input.\n";

// Every command's usage, for `mambabev-eval --help` and a missing or unknown command.
std::string Usage() {
  return absl::StrCat("usage:\n", kDetectionUsage, kMotionUsage, kPlanningUsage,
                      kVelocityFloorUsage, kNotes,
                      "mambabev-eval <command> --help lists the command's flags.\n");
}

// An error of the inputs (exit 2) or of writing outputs (exit 1).
struct CliError {
  int exit_code;
  absl::Status status;
};

// The flags the commands read (each takes its own: Command::spec), as one struct.
struct Flags {
  std::string scenes, pred, json, plots, train;  // empty: not given
};

Flags FlagsFromCommandLine() {
  return {absl::GetFlag(FLAGS_scenes), absl::GetFlag(FLAGS_pred), absl::GetFlag(FLAGS_json),
          absl::GetFlag(FLAGS_plots), absl::GetFlag(FLAGS_train)};
}

absl::StatusOr<std::vector<Scene>> LoadScenes(const std::string& scenes_flag) {
  std::vector<std::string> paths = absl::StrSplit(scenes_flag, ',', absl::SkipEmpty());
  MAMBABEV_ASSIGN_OR_RETURN(std::vector<std::string> dirs, FindSceneDirs(paths));
  std::vector<Scene> scenes;
  std::map<std::string, std::string> token_dir;
  for (const std::string& dir : dirs) {
    MAMBABEV_ASSIGN_OR_RETURN(Scene scene, ReadScene(dir, {/*check_images=*/false}));
    for (const Frame& f : scene.frames) {
      auto [it, inserted] = token_dir.emplace(f.sample_token, dir);
      if (!inserted) {
        return absl::InvalidArgumentError(absl::StrCat(
            dir, "/scene.json: sample \"", f.sample_token, "\" also appears in ", it->second));
      }
    }
    scenes.push_back(std::move(scene));
  }
  return scenes;
}

absl::Status WriteJson(const Json& doc, const std::string& path) {
  std::ofstream out(path, std::ios::trunc);
  out << doc.dump(2) << "\n";
  if (!out) return absl::PermissionDeniedError(absl::StrCat(path, ": cannot write"));
  return absl::OkStatus();
}

void WarnDetectionInputs(const std::vector<DetectionSample>& samples, std::ostream& err) {
  std::array<int64_t, kNumDetectionClasses> gt_per_class{};
  int64_t unknown_points = 0;
  for (const DetectionSample& s : samples) {
    for (const DetectionBox& b : s.gt) {
      ++gt_per_class[b.class_index];
      unknown_points += b.num_pts < 0 ? 1 : 0;
    }
  }
  for (int c = 0; c < kNumDetectionClasses; ++c) {
    if (gt_per_class[c] == 0) {
      err << "warning: class " << DetectionClassNames()[c]
          << " has no ground truth: AP 0 and TP errors 1 (as the devkit)\n";
    }
  }
  if (unknown_points > 0) {
    err << "warning: " << unknown_points
        << " ground-truth boxes have unknown point counts (-1) and are kept by the "
           "zero-points filter\n";
  }
}

absl::Status RequireGroundTruth(const std::vector<Scene>& scenes) {
  for (const Scene& scene : scenes) {
    for (size_t i = 0; i < scene.frames.size(); ++i) {
      if (!scene.frames[i].ground_truth.has_value()) {
        return absl::InvalidArgumentError(absl::StrCat("scene \"", scene.name, "\": frames[", i,
                                                       "] (sample \"", scene.frames[i].sample_token,
                                                       "\"): no ground_truth"));
      }
    }
  }
  return absl::OkStatus();
}

// Input errors are returned as exit 2; output errors as exit 1.
CliError RunDetection(const Flags& flags, std::ostream& out, std::ostream& err) {
  const auto bad = [](absl::Status s) { return CliError{kEvalExitBadInput, std::move(s)}; };
  const DetectionConfig config;
  auto scenes = LoadScenes(flags.scenes);
  if (!scenes.ok()) return bad(scenes.status());
  auto submission = ReadSubmission(flags.pred, config.max_boxes_per_sample);
  if (!submission.ok()) return bad(submission.status());
  auto gt = DetectionGroundTruth(*scenes);
  if (!gt.ok()) return bad(gt.status());
  auto samples = JoinDetections(*std::move(gt), *std::move(submission), flags.pred);
  if (!samples.ok()) return bad(samples.status());
  WarnDetectionInputs(*samples, err);
  const DetectionMetrics metrics = EvaluateDetection(*std::move(samples), config);
  out << FormatDetectionSummary(metrics);
  if (!flags.json.empty()) {
    const absl::Status s = WriteJson(DetectionMetricsToJson(metrics), flags.json);
    if (!s.ok()) return {kEvalExitFailure, s};
  }
  if (!flags.plots.empty()) {
    const absl::Status s = WritePrPlots(metrics, flags.plots);
    if (!s.ok()) return {kEvalExitFailure, s};
  }
  return {kEvalExitOk, absl::OkStatus()};
}

// Shared loading for motion and planning: scenes with ground truth and one prediction per frame.
absl::Status LoadE2e(const Flags& flags, const E2eRequirements& required,
                     std::vector<Scene>* scenes, std::vector<E2eSamplePrediction>* preds) {
  MAMBABEV_ASSIGN_OR_RETURN(*scenes, LoadScenes(flags.scenes));
  MAMBABEV_RETURN_IF_ERROR(RequireGroundTruth(*scenes));
  MAMBABEV_ASSIGN_OR_RETURN(Json doc, ParseJsonFile(flags.pred));
  MAMBABEV_ASSIGN_OR_RETURN(E2ePredictions parsed, ParseE2ePredictions(doc, flags.pred, required));
  MAMBABEV_ASSIGN_OR_RETURN(*preds, PredictionsForFrames(*scenes, std::move(parsed), flags.pred));
  return absl::OkStatus();
}

CliError RunMotion(const Flags& flags, std::ostream& out, std::ostream& err) {
  std::vector<Scene> scenes;
  std::vector<E2eSamplePrediction> preds;
  absl::Status s = LoadE2e(flags, {/*agents=*/true, /*ego_plan=*/false}, &scenes, &preds);
  if (!s.ok()) return {kEvalExitBadInput, s};
  std::vector<MotionSample> samples;
  size_t k = 0;
  for (const Scene& scene : scenes) {
    for (const Frame& f : scene.frames) {
      samples.push_back({f.ground_truth->boxes, std::move(preds[k++].agents)});
    }
  }
  const MotionConfig config;
  const MotionMetrics m = EvaluateMotion(samples, config);
  if (m.vehicle.num_gt + m.pedestrian.num_gt == 0) {
    err << "warning: no ground-truth box has a full future; EPA is undefined (null)\n";
  }
  out << FormatMotionSummary(m);
  if (!flags.json.empty()) {
    s = WriteJson(MotionMetricsToJson(m, config), flags.json);
    if (!s.ok()) return {kEvalExitFailure, s};
  }
  return {kEvalExitOk, absl::OkStatus()};
}

CliError RunPlanning(const Flags& flags, std::ostream& out, std::ostream& err) {
  std::vector<Scene> scenes;
  std::vector<E2eSamplePrediction> preds;
  absl::Status s = LoadE2e(flags, {/*agents=*/false, /*ego_plan=*/true}, &scenes, &preds);
  if (!s.ok()) return {kEvalExitBadInput, s};
  std::vector<PlanningSample> samples;
  size_t k = 0;
  for (const Scene& scene : scenes) {
    for (const Frame& f : scene.frames) {
      samples.push_back({f.ground_truth->boxes, f.ground_truth->ego_future, *preds[k++].ego_plan});
    }
  }
  const PlanningConfig config;
  const PlanningMetrics m = EvaluatePlanning(samples, config);
  if (m.num_evaluated == 0) {
    err << "warning: no sample has a full ground-truth ego future; metrics are undefined (null)\n";
  }
  out << FormatPlanningSummary(m);
  if (!flags.json.empty()) {
    s = WriteJson(PlanningMetricsToJson(m, config), flags.json);
    if (!s.ok()) return {kEvalExitFailure, s};
  }
  return {kEvalExitOk, absl::OkStatus()};
}

CliError RunVelocityFloor(const Flags& flags, std::ostream& out, std::ostream& /*err*/) {
  const auto bad = [](absl::Status s) { return CliError{kEvalExitBadInput, std::move(s)}; };
  auto train_scenes = LoadScenes(flags.train);
  if (!train_scenes.ok()) return bad(train_scenes.status());
  auto train = DetectionGroundTruth(*train_scenes);
  if (!train.ok()) return bad(train.status());
  auto scenes = LoadScenes(flags.scenes);
  if (!scenes.ok()) return bad(scenes.status());
  auto heldout = DetectionGroundTruth(*scenes);
  if (!heldout.ok()) return bad(heldout.status());
  const ClassSpeeds speeds = MeanMovingSpeeds(*train);
  const auto floor = VelocityFloor(speeds, *std::move(heldout), DetectionConfig{});
  out << "class                 mean moving speed m/s (train boxes)  AVE floor m/s (evaluated boxes)\n";
  for (int c = 0; c < kNumDetectionClasses; ++c) {
    out << absl::StrFormat("%-21s %8.3f (%6d)                     %8.3f (%6d)\n",
                           DetectionClassNames()[c], speeds.mean_mps[c], speeds.moving_boxes[c],
                           floor[c].ave_mps, floor[c].boxes);
  }
  return {kEvalExitOk, absl::OkStatus()};
}

}  // namespace

int RunEvalCli(const std::vector<std::string>& args, std::ostream& out, std::ostream& err) {
  if (args.empty() || args[0] == "--help" || args[0] == "-h" || args[0] == "help") {
    (args.empty() ? err : out) << Usage();
    return args.empty() ? kEvalExitBadInput : kEvalExitOk;
  }
  struct Command {
    CommandSpec spec;
    CliError (*run)(const Flags& flags, std::ostream& out, std::ostream& err);
  };
  static const auto* const kCommands = new std::map<std::string, Command>{
      {"detection",
       {{"mambabev-eval detection",
         absl::StrCat(kDetectionUsage, kNotes),
         {"scenes", "pred", "json", "plots"},
         {"scenes", "pred"}},
        &RunDetection}},
      {"motion",
       {{"mambabev-eval motion",
         absl::StrCat(kMotionUsage, kNotes),
         {"scenes", "pred", "json"},
         {"scenes", "pred"}},
        &RunMotion}},
      {"planning",
       {{"mambabev-eval planning",
         absl::StrCat(kPlanningUsage, kNotes),
         {"scenes", "pred", "json"},
         {"scenes", "pred"}},
        &RunPlanning}},
      {"velocity_floor",
       {{"mambabev-eval velocity_floor",
         absl::StrCat(kVelocityFloorUsage, kNotes),
         {"train", "scenes"},
         {"train", "scenes"}},
        &RunVelocityFloor}},
  };
  const auto command = kCommands->find(args[0]);
  if (command == kCommands->end()) {
    err << "mambabev-eval: unknown command \"" << args[0] << "\"\n" << Usage();
    return kEvalExitBadInput;
  }
  ParsedCommandLine parsed;
  if (const std::optional<int> exit_code = HandleCommandLine(
          command->second.spec, {args.begin() + 1, args.end()}, out, err, &parsed)) {
    return *exit_code;
  }
  const CliError result = command->second.run(FlagsFromCommandLine(), out, err);
  if (!result.status.ok())
    err << "mambabev-eval " << args[0] << ": " << result.status.message() << "\n";
  return result.exit_code;
}

}  // namespace mambabev
