// The MambaBEV trainer: BEVFormer's training step on scene directories.
//
// Step i (0-based):
//   1. Samples: positions i*batch .. i*batch+batch-1 of an endless sequence of epochs, each a
//      permutation of the dataset's samples drawn from (seed, epoch).
//   2. Temporal queue per sample (SceneDataset::QueueFrames, choice drawn from (seed, i)): the
//      history frames run one after another in eval mode without gradients, each fusing the BEV
//      map of the one before (the first has none), as BEVFormer's obtain_history_bev, through
//      the BEV encoder only (MambaBEV::EncodeBev); their last BEV map is the sample's previous
//      BEV.
//   3. The batch of samples runs in training mode with gradients (dropout masks drawn from
//      torch's generator seeded from (seed, i)) without the end-to-end heads
//      (EndToEndHeads::kSkip); DetectionLoss over every decoder layer. With the motion or planning
//      head in the config, the heads then run once, on the training agents (end_to_end_loss.h:
//      the last layer's matched queries and the top-scoring others), and their losses join the
//      total.
//   With TrainerOptions::autocast bfloat16, steps 2 and 3 run under CPU autocast, each pass in
//   a scope of its own (a cast cached while gradients are off must not serve the pass that
//   needs them), and their outputs are cast back to float32.
//   4. A non-finite loss or gradient norm skips the update (counted, reported); otherwise
//      gradients are clipped and AdamW steps with LearningRateAt(i).
// The weights start from torch::manual_seed(seed). Every random draw of step i depends only on
// (seed, i), so a run resumed from a checkpoint after step n repeats the uninterrupted run's
// steps n+1.. exactly (same machine, same thread count).
//
// Threading: one thread drives a Trainer; LibTorch parallelises inside operators.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "model/core/config.h"
#include "model/mambabev.h"
#include "train/checkpoint.h"
#include "model/head/motion_head.h"
#include "model/head/planning_head.h"
#include "train/detection_loss.h"
#include "train/end_to_end_loss.h"
#include "train/lr_schedule.h"
#include "train/scene_dataset.h"
#include "train/training_optimizer.h"

namespace mambabev {

struct TrainerOptions {
  // Scene directories or directories of scene directories (FindSceneDirs).
  std::vector<std::string> scene_paths;
  ModelConfig model = Preset("small");
  int64_t steps = 1000;  // optimisation steps of the whole run (the schedule's total_iters)
  int64_t batch = 1;     // samples per step
  // Frames per temporal queue including the sample: BEVFormer's queue_length (tiny 3, base 4).
  int64_t queue_length = 3;
  // Which frames before the sample make the queue: BEVFormer's one left out at random, or the
  // latest (scene_dataset.h).
  QueueChoice queue_choice = QueueChoice::kDropOne;
  uint64_t seed = 0;
  OptimizerOptions optimizer;
  // base_lr and total_iters are taken from optimizer.lr and steps.
  LrScheduleOptions schedule;
  DetectionLossOptions loss;
  EndToEndLossOptions end_to_end_loss;  // used with config.motion_head / planning_head
  // The forward passes' compute precision (history frames and the training batch): kFloat32, or
  // kBFloat16 for LibTorch's CPU autocast (convolutions and matrix products in bfloat16, the
  // precision-sensitive ops in float32). Weights, gradients, optimiser state, the network's
  // outputs as the losses read them and the losses stay float32.
  torch::ScalarType autocast = torch::kFloat32;
  // Steps skipped for a non-finite loss or gradient before training stops.
  int64_t max_skipped_steps = 10;

  // "" when valid, else the first problem ("batch must be positive; was 0"). With an end-to-end
  // head, the config's future steps must be the scene format's (kFutureSteps at kFutureStepS,
  // scene/scene.h).
  std::string Problem() const;
};

// What one step did.
struct StepReport {
  int64_t iteration = 0;  // the step's index (0-based)
  double lr = 0.0;        // head learning rate (the backbone's is lr * backbone_lr_mult)
  double loss = 0.0;      // total: every decoder layer's detection loss + the end-to-end parts
  double loss_cls = 0.0;  // last decoder layer's parts
  double loss_box = 0.0;
  std::vector<double> layer_cls, layer_box;  // every layer, the last last
  bool end_to_end = false;  // the config has a motion or planning head; else the next three are 0
  double loss_motion = 0.0;  // MotionLoss::traj (0 without the motion head)
  double loss_mode = 0.0;    // MotionLoss::mode
  double loss_plan = 0.0;    // ComputePlanningLoss (0 without the planning head)
  int64_t num_gt = 0;         // ground-truth boxes in the batch
  double grad_norm = 0.0;     // before clipping
  int64_t history_frames = 0; // frames run without gradients for the batch's queues (0 without
                              // temporal fusion, whose network never reads them)
  bool skipped = false;       // no update: non-finite loss or gradient norm
  std::string samples;        // the batch's frames, "DIR frame N; ..."
};

class Trainer {
 public:
  // Opens the dataset, builds the network (seeded) and the optimiser. InvalidArgument for bad
  // options; the dataset's errors as SceneDataset::Open returns them.
  static absl::StatusOr<std::unique_ptr<Trainer>> Create(const TrainerOptions& options);

  // Takes step iteration(). Errors: a frame that fails to load (its message names the frame),
  // or FailedPrecondition once more than max_skipped_steps steps were skipped.
  absl::StatusOr<StepReport> Step();
  bool done() const { return state_.iteration >= options_.steps; }

  // See checkpoint.h. Resume checks that the checkpoint's seed, batch and queue length equal
  // this run's (FailedPrecondition naming the field otherwise).
  absl::Status SaveCheckpoint(const std::string& dir) const;
  absl::Status Resume(const std::string& dir);

  int64_t iteration() const { return state_.iteration; }
  int64_t skipped_steps() const { return state_.skipped_steps; }
  const TrainerOptions& options() const { return options_; }
  const SceneDataset& dataset() const { return *dataset_; }
  MambaBEV& model() { return model_; }

 private:
  Trainer(const TrainerOptions& options, std::unique_ptr<SceneDataset> dataset);
  std::vector<size_t> BatchSamples(int64_t iteration);
  absl::StatusOr<torch::Tensor> HistoryBev(const SampleRef& sample,
                                           const std::vector<size_t>& queue);
  // The end-to-end heads' losses on the training agents, added to *total; parts into *report.
  void AddEndToEndLosses(const BatchInput& input, const BatchOutput& out,
                         const DetectionLoss& detection,
                         const std::vector<DetectionTargets>& targets,
                         const std::vector<size_t>& samples, torch::Tensor* total,
                         StepReport* report);

  TrainerOptions options_;
  std::unique_ptr<SceneDataset> dataset_;
  MambaBEV model_{nullptr};
  std::shared_ptr<MotionHeadImpl> motion_head_;      // the model's, or null without one
  std::shared_ptr<PlanningHeadImpl> planning_head_;  // the model's, or null without one
  std::unique_ptr<TrainingOptimizer> optimizer_;
  TrainerState state_;
  int64_t order_epoch_ = -1;       // epoch of order_
  std::vector<size_t> order_;      // sample permutation of order_epoch_
};

}  // namespace mambabev
