#include "train/heldout_evaluation.h"

#include <chrono>
#include <optional>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "base/status_macros.h"

namespace mambabev {
namespace {

constexpr char kEvalHeader[] = "step,mAP,NDS,mATE,mASE,mAOE,mAVE,mAAE,frames,seconds";

absl::Status Prefixed(const absl::Status& status) {
  return absl::Status(status.code(), absl::StrCat("--eval_scenes: ", status.message()));
}

// The decoded detections of one frame as EgoDetection values.
std::vector<EgoDetection> ToEgoDetections(const Detections& detections) {
  const torch::Tensor boxes = detections.boxes.to(torch::kCPU, torch::kDouble).contiguous();
  const torch::Tensor scores = detections.scores.to(torch::kCPU, torch::kDouble).contiguous();
  const torch::Tensor labels = detections.labels.to(torch::kCPU, torch::kLong).contiguous();
  const auto b = boxes.accessor<double, 2>();
  const auto s = scores.accessor<double, 1>();
  const auto l = labels.accessor<int64_t, 1>();
  std::vector<EgoDetection> out;
  for (int64_t i = 0; i < boxes.size(0); ++i) {
    EgoDetection d;
    d.class_name = ClassNames()[static_cast<size_t>(l[i])];
    d.center = {b[i][0], b[i][1], b[i][2]};
    d.size_wlh = {b[i][3], b[i][4], b[i][5]};
    d.yaw = b[i][6];
    d.velocity = {b[i][7], b[i][8]};
    d.score = s[i];
    out.push_back(std::move(d));
  }
  return out;
}

}  // namespace

absl::StatusOr<std::unique_ptr<HeldOutEvaluator>> HeldOutEvaluator::Open(
    const std::vector<std::string>& paths, const ModelConfig& config) {
  absl::StatusOr<std::unique_ptr<SceneDataset>> inputs = SceneDataset::Open(paths, config);
  if (!inputs.ok()) return Prefixed(inputs.status());
  absl::StatusOr<std::unique_ptr<DetectionScorer>> scorer = DetectionScorer::Open(paths);
  if (!scorer.ok()) return Prefixed(scorer.status());
  const std::vector<size_t>& frames = (*scorer)->frames_per_scene();
  bool same = frames.size() == (*inputs)->num_scenes();
  for (size_t s = 0; same && s < frames.size(); ++s) same = frames[s] == (*inputs)->num_frames(s);
  if (!same) return absl::InternalError("--eval_scenes: the scene readers disagree on the frames");
  return std::unique_ptr<HeldOutEvaluator>(
      new HeldOutEvaluator(*std::move(inputs), *std::move(scorer), config));
}

absl::StatusOr<HeldOutResult> HeldOutEvaluator::Evaluate(MambaBEV& model, int64_t step) const {
  const auto start = std::chrono::steady_clock::now();
  torch::NoGradGuard no_grad;
  model->eval();
  std::vector<std::vector<std::vector<EgoDetection>>> detections(inputs_->num_scenes());
  for (size_t s = 0; s < inputs_->num_scenes(); ++s) {
    torch::Tensor bev;  // undefined: the scene's first frame has no previous map
    for (size_t f = 0; f < inputs_->num_frames(s); ++f) {
      const std::optional<size_t> previous = f > 0 ? std::optional<size_t>(f - 1) : std::nullopt;
      MAMBABEV_ASSIGN_OR_RETURN(const FrameInput input, inputs_->LoadFrame(s, f, previous));
      const BatchOutput out = model->forward(StackFrames({input}, {bev}, config_));
      detections[s].push_back(ToEgoDetections(out.detections[0]));
      bev = out.bev[0];
    }
  }
  HeldOutResult result;
  result.step = step;
  MAMBABEV_ASSIGN_OR_RETURN(result.score, scorer_->Score(detections));
  result.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return result;
}

std::string EvaluationLine(const HeldOutResult& r) {
  const auto& e = r.score.tp_errors;
  return absl::StrFormat(
      "eval step %d: mAP %.4f NDS %.4f (mATE %.3f mASE %.3f mAOE %.3f mAVE %.3f mAAE %.3f), "
      "%d frames, %.1f s",
      r.step, r.score.mean_ap, r.score.nd_score, e[0], e[1], e[2], e[3], e[4], r.score.frames,
      r.seconds);
}

absl::StatusOr<EvalCsv> EvalCsv::Open(const std::string& path, int64_t keep_below_step) {
  std::vector<std::string> kept;
  if (keep_below_step > 0) {
    std::ifstream in(path);
    std::string line;
    while (std::getline(in, line)) {
      int64_t step = 0;
      const std::vector<std::string> fields = absl::StrSplit(line, ',');
      if (absl::SimpleAtoi(fields[0], &step) && step < keep_below_step) kept.push_back(line);
    }
  }
  EvalCsv csv(path);
  csv.out_.open(path, std::ios::trunc);
  csv.out_ << kEvalHeader << "\n";
  for (const std::string& row : kept) csv.out_ << row << "\n";
  csv.out_.flush();
  if (!csv.out_) return absl::InternalError(absl::StrCat("cannot write ", path));
  return csv;
}

absl::Status EvalCsv::Append(const HeldOutResult& r) {
  const auto& e = r.score.tp_errors;
  out_ << absl::StrFormat("%d,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%d,%.3f\n", r.step,
                          r.score.mean_ap, r.score.nd_score, e[0], e[1], e[2], e[3], e[4],
                          r.score.frames, r.seconds);
  out_.flush();
  if (!out_) return absl::InternalError(absl::StrCat("cannot write ", path_));
  return absl::OkStatus();
}

}  // namespace mambabev
