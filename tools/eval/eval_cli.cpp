#include "tools/eval/eval_cli.h"

#include <fstream>
#include <map>
#include <set>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "tools/eval/detection_input.h"
#include "tools/eval/detection_report.h"
#include "tools/eval/e2e_predictions.h"
#include "tools/eval/motion_eval.h"
#include "tools/eval/planning_eval.h"
#include "tools/eval/velocity_floor.h"
#include "scene/scene_io.h"
#include "base/status_macros.h"
#include "scene/subcommand_flags.h"

namespace mambabev {
namespace {

constexpr char kUsage[] =
    "usage:\n"
    "  mambabev-eval detection --scenes=DIR[,DIR...] --pred=SUBMISSION.json [--json=OUT]"
    " [--plots=DIR]\n"
    "  mambabev-eval motion    --scenes=DIR[,DIR...] --pred=E2E.json [--json=OUT]\n"
    "  mambabev-eval planning  --scenes=DIR[,DIR...] --pred=E2E.json [--json=OUT]\n"
    "  mambabev-eval velocity_floor --train=DIR[,DIR...] --scenes=DIR[,DIR...]\n"
    "    The velocity error on --scenes of guessing each box's speed as its class's mean over the\n"
    "    moving boxes of --train: what one frame's appearance gives (tools/eval/velocity_floor.h).\n"
    "Each --scenes (and --train) entry is a scene directory or a directory holding scene directories.\n"
    "Exit codes: 0 ok, 1 an output could not be written, 2 usage error or invalid input.\n";

// An error of the inputs (exit 2) or of writing outputs (exit 1).
struct CliError {
  int exit_code;
  absl::Status status;
};

using Flags = SubcommandFlags;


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
  auto scenes = LoadScenes(flags.at("scenes"));
  if (!scenes.ok()) return bad(scenes.status());
  auto submission = ReadSubmission(flags.at("pred"), config.max_boxes_per_sample);
  if (!submission.ok()) return bad(submission.status());
  auto gt = DetectionGroundTruth(*scenes);
  if (!gt.ok()) return bad(gt.status());
  auto samples = JoinDetections(*std::move(gt), *std::move(submission), flags.at("pred"));
  if (!samples.ok()) return bad(samples.status());
  WarnDetectionInputs(*samples, err);
  const DetectionMetrics metrics = EvaluateDetection(*std::move(samples), config);
  out << FormatDetectionSummary(metrics);
  if (flags.count("json")) {
    const absl::Status s = WriteJson(DetectionMetricsToJson(metrics), flags.at("json"));
    if (!s.ok()) return {kEvalExitFailure, s};
  }
  if (flags.count("plots")) {
    const absl::Status s = WritePrPlots(metrics, flags.at("plots"));
    if (!s.ok()) return {kEvalExitFailure, s};
  }
  return {kEvalExitOk, absl::OkStatus()};
}

// Shared loading for motion and planning: scenes with ground truth and one prediction per frame.
absl::Status LoadE2e(const Flags& flags, const E2eRequirements& required,
                     std::vector<Scene>* scenes, std::vector<E2eSamplePrediction>* preds) {
  MAMBABEV_ASSIGN_OR_RETURN(*scenes, LoadScenes(flags.at("scenes")));
  MAMBABEV_RETURN_IF_ERROR(RequireGroundTruth(*scenes));
  MAMBABEV_ASSIGN_OR_RETURN(Json doc, ParseJsonFile(flags.at("pred")));
  MAMBABEV_ASSIGN_OR_RETURN(E2ePredictions parsed,
                                  ParseE2ePredictions(doc, flags.at("pred"), required));
  MAMBABEV_ASSIGN_OR_RETURN(
      *preds, PredictionsForFrames(*scenes, std::move(parsed), flags.at("pred")));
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
  if (flags.count("json")) {
    s = WriteJson(MotionMetricsToJson(m, config), flags.at("json"));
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
  if (flags.count("json")) {
    s = WriteJson(PlanningMetricsToJson(m, config), flags.at("json"));
    if (!s.ok()) return {kEvalExitFailure, s};
  }
  return {kEvalExitOk, absl::OkStatus()};
}

CliError RunVelocityFloor(const Flags& flags, std::ostream& out) {
  const auto bad = [](absl::Status s) { return CliError{kEvalExitBadInput, std::move(s)}; };
  auto train_scenes = LoadScenes(flags.at("train"));
  if (!train_scenes.ok()) return bad(train_scenes.status());
  auto train = DetectionGroundTruth(*train_scenes);
  if (!train.ok()) return bad(train.status());
  auto scenes = LoadScenes(flags.at("scenes"));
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
    (args.empty() ? err : out) << kUsage;
    return args.empty() ? kEvalExitBadInput : kEvalExitOk;
  }
  const std::string& command = args[0];
  if (command != "detection" && command != "motion" && command != "planning" &&
      command != "velocity_floor") {
    err << "error: unknown command \"" << command << "\"\n" << kUsage;
    return kEvalExitBadInput;
  }
  const bool floor = command == "velocity_floor";
  std::set<std::string> allowed = {"scenes"};
  if (floor) {
    allowed.insert("train");
  } else {
    allowed.insert({"pred", "json"});
  }
  if (command == "detection") allowed.insert("plots");
  const absl::StatusOr<Flags> flags =
      ParseSubcommandFlags(args, allowed, {"scenes", floor ? "train" : "pred"});
  if (!flags.ok()) {
    err << "error: " << flags.status().message() << "\n" << kUsage;
    return kEvalExitBadInput;
  }
  const CliError result = command == "detection" ? RunDetection(*flags, out, err)
                          : command == "motion"  ? RunMotion(*flags, out, err)
                          : floor                ? RunVelocityFloor(*flags, out)
                                                 : RunPlanning(*flags, out, err);
  if (!result.status.ok()) err << "error: " << result.status.message() << "\n";
  return result.exit_code;
}

}  // namespace mambabev
