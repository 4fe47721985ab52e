// Periodic evaluation while training: the network streams every held-out scene frame by frame,
// as one session on the server would (eval mode, no gradients, the previous frame's BEV map,
// CAN vector and ego motion; the first frame of a scene without a previous map), its decoded
// detections are scored with the project's nuScenes metrics (detection_scoring.h), and each
// evaluation is a row of OUT/eval.csv.
//
// Evaluation changes nothing that training depends on: no weight, BatchNorm statistic or random
// stream is touched (the trainer reseeds every step), so a run with evaluations takes the same
// steps as one without.
//
// Threading: one thread at a time, the one that trains the network.
#pragma once

#include <cstdint>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "model/core/config.h"
#include "model/mambabev.h"
#include "train/detection_scoring.h"
#include "train/scene_dataset.h"

namespace mambabev {

struct HeldOutResult {
  int64_t step = 0;  // optimisation steps taken before the evaluation
  DetectionScore score;
  double seconds = 0.0;  // wall time of the evaluation
};

class HeldOutEvaluator {
 public:
  // The scenes as network inputs (SceneDataset::Open) and as ground truth (DetectionScorer);
  // their errors as those return them, prefixed with "--eval_scenes: ".
  static absl::StatusOr<std::unique_ptr<HeldOutEvaluator>> Open(
      const std::vector<std::string>& paths, const ModelConfig& config);

  // Streams every scene through `model` and scores the detections. The model is left in eval
  // mode. Errors: a frame that fails to load (named).
  absl::StatusOr<HeldOutResult> Evaluate(MambaBEV& model, int64_t step) const;

 private:
  HeldOutEvaluator(std::unique_ptr<SceneDataset> inputs, std::unique_ptr<DetectionScorer> scorer,
                   ModelConfig config)
      : inputs_(std::move(inputs)), scorer_(std::move(scorer)), config_(std::move(config)) {}

  std::unique_ptr<SceneDataset> inputs_;
  std::unique_ptr<DetectionScorer> scorer_;
  ModelConfig config_;
};

// "eval step 500: mAP 0.0123 NDS 0.0456 (mATE 1.02 mASE 0.31 mAOE 0.95 mAVE 2.10 mAAE 0.40),
//  80 frames, 3.1 s".
std::string EvaluationLine(const HeldOutResult& result);

// OUT/eval.csv: step,mAP,NDS,mATE,mASE,mAOE,mAVE,mAAE,frames,seconds. Opened like LossCsv: rows
// of an existing file with a step below keep_below_step are kept (a resumed run), 0 starts anew.
class EvalCsv {
 public:
  static absl::StatusOr<EvalCsv> Open(const std::string& path, int64_t keep_below_step);
  absl::Status Append(const HeldOutResult& result);

 private:
  explicit EvalCsv(std::string path) : path_(std::move(path)) {}
  std::string path_;
  std::ofstream out_;
};

}  // namespace mambabev
