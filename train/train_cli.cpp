#include "train/train_cli.h"

#include <torch/torch.h>

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <optional>

#include "absl/flags/flag.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "base/command_line.h"
#include "model/core/config_json.h"
#include "model/core/dtype_name.h"
#include "tools/flags/tool_flags.h"
#include "train/heldout_evaluation.h"
#include "train/trainer.h"
#include "train/training_log.h"

ABSL_FLAG(std::string, preset, "small",
          "model: a preset (small, tiny, base, each also with -e2e) or a config JSON file");
ABSL_FLAG(int64_t, steps, mambabev::TrainerOptions{}.steps, "optimisation steps of the whole run");
ABSL_FLAG(int64_t, batch, mambabev::TrainerOptions{}.batch, "samples per step");
ABSL_FLAG(double, lr, mambabev::TrainerOptions{}.optimizer.lr, "head learning rate (AdamW)");
ABSL_FLAG(double, backbone_lr_mult, mambabev::TrainerOptions{}.optimizer.backbone_lr_mult,
          "the image backbone's learning rate as a multiple of --lr");
ABSL_FLAG(uint64_t, seed, mambabev::TrainerOptions{}.seed,
          "seed of the initial weights, the sample order and the augmentations");
ABSL_FLAG(int64_t, queue_length, mambabev::TrainerOptions{}.queue_length,
          "frames per training sample: the current one and its history");
ABSL_FLAG(std::string, queue_frames,
          std::string(mambabev::QueueChoiceName(mambabev::TrainerOptions{}.queue_choice)),
          "which history frames a queue holds: drop_one or latest");
ABSL_FLAG(int64_t, warmup_iters, mambabev::TrainerOptions{}.schedule.warmup_iters,
          "linear learning-rate warm-up steps (0: none)");
ABSL_FLAG(int, threads, 0, "LibTorch intra-op threads; 0: LibTorch's default");
ABSL_FLAG(std::string, autocast, mambabev::DtypeName(mambabev::TrainerOptions{}.autocast),
          "precision of the forward pass: float32 or bfloat16");
ABSL_FLAG(int64_t, checkpoint_every, 500, "checkpoint every this many steps (0: only the last)");
ABSL_FLAG(int64_t, log_every, 10, "a progress line every this many steps when not on a terminal");
ABSL_FLAG(int64_t, max_skipped_steps, mambabev::TrainerOptions{}.max_skipped_steps,
          "stop after this many steps skipped for non-finite losses or gradients");
ABSL_FLAG(std::string, resume, "", "continue the run from this checkpoint directory");
ABSL_FLAG(std::string, eval_scenes, "",
          "held-out scenes evaluated along the way and at the end, as --scenes");
ABSL_FLAG(int64_t, eval_every, 0,
          "evaluate --eval_scenes before every this many steps (0: only after the last)");

namespace mambabev {
namespace {

static_assert(kTrainExitBadInput == kExitUsageError);

constexpr char kUsage[] =
    "  mambabev-train --scenes=DIR[,DIR...] --out=DIR "
    "[--preset=small|tiny|base[-e2e]|CONFIG.json]\n"
    "         [--steps=1000] [--batch=1] [--lr=2e-4] [--backbone_lr_mult=0.1] [--seed=0]\n"
    "         [--queue_length=3] [--queue_frames=drop_one|latest] [--warmup_iters=500] "
    "[--threads=0]\n"
    "         [--checkpoint_every=500] [--log_every=10] [--max_skipped_steps=10] "
    "[--resume=CHECKPOINT_DIR]\n"
    "         [--eval_scenes=DIR[,DIR...]] [--eval_every=0] [--autocast=float32|bfloat16]\n"
    "Each --scenes entry is a scene directory or a directory holding scene directories.\n"
    "Writes OUT/losses.csv, OUT/loss_curve.png, OUT/checkpoints/step-NNNNNNNN/, and with\n"
    "--eval_scenes OUT/eval.csv (held-out mAP, NDS and TP errors every --eval_every steps and at "
    "the end).\n"
    "Ctrl-C (SIGINT) or SIGTERM: checkpoints the current step and exits; a second one kills at "
    "once.\n"
    "Exit codes: 0 ok, 1 training stopped (bad data, non-finite losses, I/O), 2 usage or input "
    "error,\n"
    "3 interrupted (checkpoint written; continue with --resume).\n";

const CommandSpec& Spec() {
  static const CommandSpec* const kSpec = new CommandSpec{
      "mambabev-train",
      kUsage,
      {"scenes", "out", "preset", "steps", "batch", "lr", "backbone_lr_mult", "seed",
       "queue_length", "queue_frames", "warmup_iters", "threads", "autocast", "checkpoint_every",
       "log_every", "max_skipped_steps", "resume", "eval_scenes", "eval_every"},
      {"scenes", "out"}};
  return *kSpec;
}

absl::StatusOr<ModelConfig> ModelFromFlag(const std::string& preset) {
  try {
    return absl::EndsWith(preset, ".json") ? ConfigFromFile(preset) : Preset(preset);
  } catch (const std::exception& e) {
    return absl::InvalidArgumentError(absl::StrCat("--preset: ", e.what()));
  }
}

struct RunFlags {
  TrainerOptions trainer;
  std::string out_dir;
  std::string resume;
  int threads = 0;               // 0: LibTorch's default
  int64_t checkpoint_every = 0;  // 0: only the last step
  int64_t log_every = 0;
  std::vector<std::string> eval_scenes;  // empty: no evaluation
  int64_t eval_every = 0;                // 0: only after the last step
};

absl::StatusOr<RunFlags> RunFlagsFromCommandLine() {
  RunFlags run;
  TrainerOptions& t = run.trainer;
  t.scene_paths = absl::StrSplit(absl::GetFlag(FLAGS_scenes), ',', absl::SkipEmpty());
  run.out_dir = absl::GetFlag(FLAGS_out);
  run.resume = absl::GetFlag(FLAGS_resume);
  run.eval_scenes = absl::StrSplit(absl::GetFlag(FLAGS_eval_scenes), ',', absl::SkipEmpty());
  absl::StatusOr<ModelConfig> model = ModelFromFlag(absl::GetFlag(FLAGS_preset));
  if (!model.ok()) return model.status();
  t.model = *model;
  const std::string autocast = absl::GetFlag(FLAGS_autocast);
  const std::optional<torch::ScalarType> dtype = DtypeFromName(autocast);
  if (dtype != torch::kFloat && dtype != torch::kBFloat16) {
    return absl::InvalidArgumentError(
        absl::StrCat("--autocast must be float32 or bfloat16; was \"", autocast, "\""));
  }
  t.autocast = *dtype;
  const std::string queue_frames = absl::GetFlag(FLAGS_queue_frames);
  const std::optional<QueueChoice> choice = ParseQueueChoice(queue_frames);
  if (!choice) {
    return absl::InvalidArgumentError(
        absl::StrCat("--queue_frames must be drop_one or latest; was \"", queue_frames, "\""));
  }
  t.queue_choice = *choice;
  t.steps = absl::GetFlag(FLAGS_steps);
  t.batch = absl::GetFlag(FLAGS_batch);
  t.optimizer.lr = absl::GetFlag(FLAGS_lr);
  t.optimizer.backbone_lr_mult = absl::GetFlag(FLAGS_backbone_lr_mult);
  t.seed = absl::GetFlag(FLAGS_seed);
  t.queue_length = absl::GetFlag(FLAGS_queue_length);
  t.schedule.warmup_iters = absl::GetFlag(FLAGS_warmup_iters);
  t.max_skipped_steps = absl::GetFlag(FLAGS_max_skipped_steps);
  run.threads = absl::GetFlag(FLAGS_threads);
  run.checkpoint_every = absl::GetFlag(FLAGS_checkpoint_every);
  run.log_every = absl::GetFlag(FLAGS_log_every);
  run.eval_every = absl::GetFlag(FLAGS_eval_every);
  if (run.threads < 0)
    return absl::InvalidArgumentError(absl::StrCat("--threads must be >= 0; was ", run.threads));
  if (run.checkpoint_every < 0 || run.log_every <= 0)
    return absl::InvalidArgumentError("--checkpoint_every must be >= 0 and --log_every positive");
  if (run.eval_every < 0)
    return absl::InvalidArgumentError(absl::StrCat("--eval_every must be >= 0; was ", run.eval_every));
  if (run.eval_every > 0 && run.eval_scenes.empty())
    return absl::InvalidArgumentError("--eval_every needs --eval_scenes");
  if (std::string p = t.Problem(); !p.empty()) return absl::InvalidArgumentError(p);
  return run;
}

struct Evaluation {
  std::unique_ptr<HeldOutEvaluator> evaluator;
  std::optional<EvalCsv> csv;
};

std::string CheckpointDir(const std::string& out_dir, int64_t iteration) {
  return absl::StrFormat("%s/checkpoints/step-%08d", out_dir, iteration);
}

// Held-out evaluation of the current weights: a line on `out`, a row of eval.csv.
absl::Status Evaluate(Trainer& trainer, Evaluation& evaluation, std::ostream& out, bool terminal) {
  absl::StatusOr<HeldOutResult> result =
      evaluation.evaluator->Evaluate(trainer.model(), trainer.iteration());
  if (!result.ok()) return result.status();
  out << (terminal ? "\n" : "") << EvaluationLine(*result) << "\n" << std::flush;
  return evaluation.csv->Append(*result);
}

// Runs the steps; returns the exit code.
int Train(Trainer& trainer, const RunFlags& run, LossCsv& csv, Evaluation* evaluation,
          std::ostream& out, std::ostream& err, bool terminal,
          const std::atomic<bool>* stop_requested) {
  using Clock = std::chrono::steady_clock;
  const int64_t total = trainer.options().steps;
  const int64_t first = trainer.iteration();
  const auto start = Clock::now();
  while (!trainer.done()) {
    if (evaluation != nullptr && run.eval_every > 0 && trainer.iteration() % run.eval_every == 0) {
      if (absl::Status s = Evaluate(trainer, *evaluation, out, terminal); !s.ok()) {
        err << "mambabev-train: " << s.message() << "\n";
        return kTrainExitFailure;
      }
    }
    const auto step_start = Clock::now();
    absl::StatusOr<StepReport> report = trainer.Step();
    if (!report.ok()) {
      err << (terminal ? "\n" : "") << "mambabev-train: " << report.status().message() << "\n";
      return kTrainExitFailure;
    }
    const double step_s = std::chrono::duration<double>(Clock::now() - step_start).count();
    const double elapsed_s = std::chrono::duration<double>(Clock::now() - start).count();
    const double steps_per_s = static_cast<double>(trainer.iteration() - first) / elapsed_s;
    if (absl::Status s = csv.Append(*report, step_s); !s.ok()) {
      err << "mambabev-train: " << s.message() << "\n";
      return kTrainExitFailure;
    }
    if (report->skipped) {
      err << (terminal ? "\n" : "") << "mambabev-train: step " << report->iteration
          << " skipped (non-finite loss " << report->loss << " or gradient norm "
          << report->grad_norm << ") on " << report->samples << "; " << trainer.skipped_steps()
          << " skipped so far\n";
    }
    const std::string line = ProgressLine(*report, total, steps_per_s);
    if (terminal) {
      out << "\r" << line << "\033[K" << std::flush;
    } else if (trainer.iteration() % run.log_every == 0 || trainer.done()) {
      out << line << "\n" << std::flush;
    }
    const bool checkpoint = trainer.done() || (run.checkpoint_every > 0 &&
                                               trainer.iteration() % run.checkpoint_every == 0);
    const bool stop = stop_requested != nullptr && stop_requested->load();
    if (checkpoint || stop) {
      if (absl::Status s = trainer.SaveCheckpoint(CheckpointDir(run.out_dir, trainer.iteration()));
          !s.ok()) {
        err << "mambabev-train: " << s.message() << "\n";
        return kTrainExitFailure;
      }
    }
    if (stop && !trainer.done()) {
      const std::string dir = CheckpointDir(run.out_dir, trainer.iteration());
      err << (terminal ? "\n" : "") << "mambabev-train: interrupted after step "
          << trainer.iteration() << " of " << total << "; checkpoint " << dir
          << "; continue with the same flags and --resume=" << dir << "\n";
      return kTrainExitInterrupted;
    }
  }
  if (terminal) out << "\n";
  if (evaluation != nullptr) {
    if (absl::Status s = Evaluate(trainer, *evaluation, out, /*terminal=*/false); !s.ok()) {
      err << "mambabev-train: " << s.message() << "\n";
      return kTrainExitFailure;
    }
  }
  return kTrainExitOk;
}

}  // namespace

int RunTrainCli(const std::vector<std::string>& args, std::ostream& out, std::ostream& err,
                bool terminal, const std::atomic<bool>* stop_requested) {
  ParsedCommandLine parsed;
  if (const std::optional<int> exit_code = HandleCommandLine(Spec(), args, out, err, &parsed)) {
    return *exit_code;
  }
  absl::StatusOr<RunFlags> run = RunFlagsFromCommandLine();
  if (!run.ok()) {
    PrintUsageError(Spec(), run.status(), err);
    return kTrainExitBadInput;
  }
  if (run->threads > 0) torch::set_num_threads(run->threads);

  absl::StatusOr<std::unique_ptr<Trainer>> trainer = Trainer::Create(run->trainer);
  if (!trainer.ok()) {
    err << "mambabev-train: " << trainer.status().message() << "\n";
    return kTrainExitBadInput;
  }
  if (!run->resume.empty()) {
    if (absl::Status s = (*trainer)->Resume(run->resume); !s.ok()) {
      err << "mambabev-train: --resume: " << s.message() << "\n";
      return kTrainExitBadInput;
    }
  }
  const SceneDataset& data = (*trainer)->dataset();
  out << "mambabev-train: " << data.counts().ToString() << "\n";
  out << "mambabev-train: preset " << run->trainer.model.name << ", steps "
      << (*trainer)->iteration() << " -> " << run->trainer.steps << ", batch "
      << run->trainer.batch << ", queue " << run->trainer.queue_length << " ("
      << QueueChoiceName(run->trainer.queue_choice) << "), "
      << torch::get_num_threads() << " threads"
      << (run->trainer.autocast == torch::kBFloat16 ? ", bfloat16 autocast" : "") << "\n";

  std::error_code ec;
  std::filesystem::create_directories(run->out_dir, ec);
  if (ec) {
    err << "mambabev-train: cannot create " << run->out_dir << ": " << ec.message() << "\n";
    return kTrainExitFailure;
  }
  absl::StatusOr<LossCsv> csv = LossCsv::Open(run->out_dir + "/losses.csv", (*trainer)->iteration());
  if (!csv.ok()) {
    err << "mambabev-train: " << csv.status().message() << "\n";
    return kTrainExitFailure;
  }
  std::optional<Evaluation> evaluation;
  if (!run->eval_scenes.empty()) {
    absl::StatusOr<std::unique_ptr<HeldOutEvaluator>> evaluator =
        HeldOutEvaluator::Open(run->eval_scenes, run->trainer.model);
    if (!evaluator.ok()) {
      err << "mambabev-train: " << evaluator.status().message() << "\n";
      return kTrainExitBadInput;
    }
    absl::StatusOr<EvalCsv> eval_csv =
        EvalCsv::Open(run->out_dir + "/eval.csv", (*trainer)->iteration());
    if (!eval_csv.ok()) {
      err << "mambabev-train: " << eval_csv.status().message() << "\n";
      return kTrainExitFailure;
    }
    evaluation = Evaluation{*std::move(evaluator), *std::move(eval_csv)};
  }
  const int code = Train(**trainer, *run, *csv, evaluation ? &*evaluation : nullptr, out, err,
                         terminal, stop_requested);
  if (!csv->points().empty()) {
    if (absl::Status s = WriteLossCurvePng(csv->points(), run->out_dir + "/loss_curve.png"); !s.ok()) {
      err << "mambabev-train: " << s.message() << "\n";
      return code == kTrainExitOk ? kTrainExitFailure : code;
    }
  }
  return code;
}

}  // namespace mambabev
