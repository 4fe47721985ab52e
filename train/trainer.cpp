#include "train/trainer.h"

#include <cmath>

#include "absl/strings/str_cat.h"
#include "base/rng.h"
#include "base/status_macros.h"
#include "train/cpu_autocast.h"

namespace mambabev {
namespace {

// Independent random streams of a run, each indexed by epoch or step.
constexpr uint64_t kOrderStream = 1;  // sample order, per epoch
constexpr uint64_t kQueueStream = 2;  // temporal queue choice, per step
constexpr uint64_t kTorchStream = 3;  // torch's generator (dropout), per step

uint64_t StreamSeed(uint64_t seed, uint64_t stream, int64_t index) {
  return DeriveSeed(DeriveSeed(seed, stream), static_cast<uint64_t>(index));
}

torch::Tensor Float32(const torch::Tensor& t) {
  return t.defined() && t.is_floating_point() ? t.to(torch::kFloat32) : t;
}

// The outputs the losses read, in float32 (after an autocast forward some are bfloat16).
BatchOutput OutputsInFloat32(BatchOutput out) {
  for (torch::Tensor* t : {&out.bev, &out.cls_logits, &out.box_codes, &out.query_features,
                           &out.motion_positions, &out.motion_logits, &out.plan})
    *t = Float32(*t);
  return out;
}

std::string Positive(const char* field, int64_t value) {
  return value > 0 ? "" : absl::StrCat(field, " must be positive; was ", value);
}

}  // namespace

std::string TrainerOptions::Problem() const {
  if (scene_paths.empty()) return "scene_paths must not be empty";
  for (const std::string& p : {Positive("steps", steps), Positive("batch", batch),
                               Positive("queue_length", queue_length)})
    if (!p.empty()) return p;
  if (max_skipped_steps < 0)
    return absl::StrCat("max_skipped_steps must be >= 0; was ", max_skipped_steps);
  if (std::string p = optimizer.Problem(); !p.empty()) return p;
  if (autocast != torch::kFloat32 && autocast != torch::kBFloat16)
    return absl::StrCat("autocast must be float32 or bfloat16; was ", c10::toString(autocast));
  if ((model.motion_head || model.planning_head) &&
      (model.future_steps != kFutureSteps || model.future_step_s != kFutureStepS)) {
    return absl::StrCat("the motion and planning heads train on scene futures of ",
                        kFutureSteps, " steps of ", kFutureStepS,
                        " s; the config has future_steps ", model.future_steps,
                        " and future_step_s ", model.future_step_s);
  }
  LrScheduleOptions s = schedule;
  s.base_lr = optimizer.lr;
  s.total_iters = steps;
  if (std::string p = s.Problem(); !p.empty()) return p;
  try {
    model.Validate();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

absl::StatusOr<std::unique_ptr<Trainer>> Trainer::Create(const TrainerOptions& options) {
  if (std::string p = options.Problem(); !p.empty()) return absl::InvalidArgumentError(p);
  MAMBABEV_ASSIGN_OR_RETURN(std::unique_ptr<SceneDataset> dataset,
                            SceneDataset::Open(options.scene_paths, options.model));
  return std::unique_ptr<Trainer>(new Trainer(options, std::move(dataset)));
}

Trainer::Trainer(const TrainerOptions& options, std::unique_ptr<SceneDataset> dataset)
    : options_(options), dataset_(std::move(dataset)) {
  options_.schedule.base_lr = options_.optimizer.lr;
  options_.schedule.total_iters = options_.steps;
  torch::manual_seed(options_.seed);
  model_ = MambaBEV(options_.model);
  optimizer_ = std::make_unique<TrainingOptimizer>(*model_, options_.optimizer);
  auto modules = model_->named_modules();
  if (options_.model.motion_head)
    motion_head_ = std::dynamic_pointer_cast<MotionHeadImpl>(modules["pts_bbox_head.motion_head"]);
  if (options_.model.planning_head)
    planning_head_ = std::dynamic_pointer_cast<PlanningHeadImpl>(modules["pts_bbox_head.planning_head"]);
  state_.seed = options_.seed;
  state_.batch = options_.batch;
  state_.queue_length = options_.queue_length;
  state_.queue_latest = options_.queue_choice == QueueChoice::kLatest ? 1 : 0;
}

std::vector<size_t> Trainer::BatchSamples(int64_t iteration) {
  const auto n = static_cast<int64_t>(dataset_->samples().size());
  std::vector<size_t> batch;
  for (int64_t b = 0; b < options_.batch; ++b) {
    const int64_t position = iteration * options_.batch + b;
    const int64_t epoch = position / n;
    if (epoch != order_epoch_) {
      // Fisher-Yates with the project's portable Rng.
      Rng rng(StreamSeed(options_.seed, kOrderStream, epoch));
      order_.resize(static_cast<size_t>(n));
      for (int64_t i = 0; i < n; ++i) order_[static_cast<size_t>(i)] = static_cast<size_t>(i);
      for (int64_t i = n - 1; i > 0; --i)
        std::swap(order_[static_cast<size_t>(i)], order_[static_cast<size_t>(rng.UniformInt(0, i))]);
      order_epoch_ = epoch;
    }
    batch.push_back(order_[static_cast<size_t>(position % n)]);
  }
  return batch;
}

absl::StatusOr<torch::Tensor> Trainer::HistoryBev(const SampleRef& sample,
                                                  const std::vector<size_t>& queue) {
  torch::Tensor bev;  // undefined: no previous map
  // Without temporal fusion the network ignores the previous map, and a history pass (eval mode,
  // no gradients) draws no random number and changes no statistic, so skipping it changes no
  // loss; the queue still names the sample's previous frame for its CAN vector and ego motion.
  if (!options_.model.temporal_fusion) return bev;
  torch::NoGradGuard no_grad;
  const CpuAutocastScope autocast(options_.autocast);
  std::optional<size_t> previous;
  for (size_t k = 0; k + 1 < queue.size(); ++k) {
    MAMBABEV_ASSIGN_OR_RETURN(const FrameInput input,
                              dataset_->LoadFrame(sample.scene, queue[k], previous));
    bev = Float32(model_->EncodeBev(StackFrames({input}, {bev}, options_.model))[0]);
    previous = queue[k];
  }
  return bev;
}

absl::StatusOr<StepReport> Trainer::Step() {
  StepReport report;
  report.iteration = state_.iteration;
  torch::manual_seed(StreamSeed(options_.seed, kTorchStream, state_.iteration));
  Rng queue_rng(StreamSeed(options_.seed, kQueueStream, state_.iteration));

  std::vector<FrameInput> current;
  std::vector<torch::Tensor> prev_bev;
  std::vector<DetectionTargets> targets;
  model_->eval();
  const std::vector<size_t> samples = BatchSamples(state_.iteration);
  for (size_t index : samples) {
    const SampleRef& sample = dataset_->samples()[index];
    const std::vector<size_t> queue =
        dataset_->QueueFrames(sample, options_.queue_length, options_.queue_choice, queue_rng);
    MAMBABEV_ASSIGN_OR_RETURN(torch::Tensor bev, HistoryBev(sample, queue));
    const std::optional<size_t> previous =
        queue.size() > 1 ? std::optional<size_t>(queue[queue.size() - 2]) : std::nullopt;
    MAMBABEV_ASSIGN_OR_RETURN(FrameInput input,
                              dataset_->LoadFrame(sample.scene, sample.frame, previous));
    current.push_back(std::move(input));
    prev_bev.push_back(bev);
    targets.push_back(dataset_->targets(index));
    report.num_gt += dataset_->targets(index).size();
    if (options_.model.temporal_fusion)
      report.history_frames += static_cast<int64_t>(queue.size()) - 1;
    absl::StrAppend(&report.samples, report.samples.empty() ? "" : "; ",
                    dataset_->Describe(sample.scene, sample.frame));
  }

  model_->train();
  const BatchInput input = StackFrames(current, prev_bev, options_.model);
  const BatchOutput out = [&] {
    const CpuAutocastScope autocast(options_.autocast);
    // AddEndToEndLosses runs the heads on the training agents: the forward pass leaves them out.
    return OutputsInFloat32(model_->forward(input, EndToEndHeads::kSkip));
  }();
  const DetectionLoss loss =
      ComputeDetectionLoss(out.cls_logits, out.box_codes, targets, options_.loss);
  torch::Tensor total = loss.total;
  AddEndToEndLosses(input, out, loss, targets, samples, &total, &report);
  report.lr = LearningRateAt(options_.schedule, state_.iteration);
  report.loss = total.item<double>();
  for (const LayerLoss& layer : loss.layers) {
    report.layer_cls.push_back(layer.cls.item<double>());
    report.layer_box.push_back(layer.box.item<double>());
  }
  report.loss_cls = report.layer_cls.back();
  report.loss_box = report.layer_box.back();

  optimizer_->ZeroGrad();
  if (std::isfinite(report.loss)) {
    total.backward();
    report.grad_norm = optimizer_->ClipGradients();
  }
  report.skipped = !std::isfinite(report.loss) || !std::isfinite(report.grad_norm);
  if (report.skipped) {
    optimizer_->ZeroGrad();
    ++state_.skipped_steps;
  } else {
    optimizer_->SetLearningRate(report.lr);
    optimizer_->Step();
  }
  ++state_.iteration;
  if (state_.skipped_steps > options_.max_skipped_steps) {
    return absl::FailedPreconditionError(absl::StrCat(
        state_.skipped_steps, " steps skipped for a non-finite loss or gradient (more than ",
        options_.max_skipped_steps, "); the last at step ", report.iteration, " on ",
        report.samples, ": loss ", report.loss, ", grad norm ", report.grad_norm));
  }
  return report;
}

void Trainer::AddEndToEndLosses(const BatchInput& input, const BatchOutput& out,
                                const DetectionLoss& detection,
                                const std::vector<DetectionTargets>& targets,
                                const std::vector<size_t>& samples, torch::Tensor* total,
                                StepReport* report) {
  if (!motion_head_ && !planning_head_) return;
  report->end_to_end = true;
  const int64_t last = out.cls_logits.size(0) - 1;
  const std::vector<Assignment>& matched = detection.last_layer_assignments;
  const torch::Tensor index =
      TrainingAgentIndex(out.cls_logits[last], matched, options_.model.motion_agents());
  const Agents agents = GatherAgents(index, out.box_codes[last], out.query_features);
  if (motion_head_) {
    const MotionOutput motion = motion_head_->forward(agents, out.bev);
    const MotionLoss loss = ComputeMotionLoss(motion.positions, motion.mode_logits,
                                              MakeAgentTargets(index, matched, targets),
                                              options_.end_to_end_loss);
    *total = *total + loss.traj + loss.mode;
    report->loss_motion = loss.traj.item<double>();
    report->loss_mode = loss.mode.item<double>();
  }
  if (planning_head_) {
    std::vector<PlanningTarget> plan_targets;
    for (size_t sample : samples) plan_targets.push_back(dataset_->planning_target(sample));
    const torch::Tensor plan =
        ComputePlanningLoss(planning_head_->forward(agents, out.bev, input.can_bus), plan_targets,
                            options_.end_to_end_loss);
    *total = *total + plan;
    report->loss_plan = plan.item<double>();
  }
}

absl::Status Trainer::SaveCheckpoint(const std::string& dir) const {
  return mambabev::SaveCheckpoint(dir, *model_, options_.model, *optimizer_, state_);
}

absl::Status Trainer::Resume(const std::string& dir) {
  MAMBABEV_ASSIGN_OR_RETURN(const TrainerState loaded, LoadCheckpoint(dir, *model_, *optimizer_));
  const auto mismatch = [&](const char* flag, auto theirs, auto ours) {
    return absl::FailedPreconditionError(absl::StrCat(dir, " was trained with --", flag, "=",
                                                      theirs, "; this run has --", flag, "=", ours));
  };
  if (loaded.seed != state_.seed) return mismatch("seed", loaded.seed, state_.seed);
  if (loaded.batch != state_.batch) return mismatch("batch", loaded.batch, state_.batch);
  if (loaded.queue_length != state_.queue_length)
    return mismatch("queue_length", loaded.queue_length, state_.queue_length);
  if (loaded.queue_latest != state_.queue_latest) {
    const auto name = [](int64_t latest) {
      return QueueChoiceName(latest ? QueueChoice::kLatest : QueueChoice::kDropOne);
    };
    return mismatch("queue_frames", name(loaded.queue_latest), name(state_.queue_latest));
  }
  state_ = loaded;
  return absl::OkStatus();
}

}  // namespace mambabev
