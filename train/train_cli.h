// The mambabev-train command line (docs/training.md):
//   mambabev-train --scenes=DIR[,DIR...] --out=DIR [--preset=small|tiny|base|CONFIG.json]
//                  [--steps=1000] [--batch=1] [--lr=2e-4] [--backbone_lr_mult=0.1] [--seed=0]
//                  [--queue_length=3] [--queue_frames=drop_one|latest] [--warmup_iters=500]
//                  [--threads=0] [--autocast=float32|bfloat16]
//                  [--checkpoint_every=500] [--log_every=10] [--max_skipped_steps=10]
//                  [--resume=CHECKPOINT_DIR] [--eval_scenes=DIR[,DIR...]] [--eval_every=0]
// Writes OUT/losses.csv, OUT/loss_curve.png and OUT/checkpoints/step-NNNNNNNN/ (checkpoint.h;
// the last one when training ends); with --eval_scenes also OUT/eval.csv (heldout_evaluation.h:
// before every --eval_every-th step and after the last). Progress goes to `out`: one line rewritten in place on a
// terminal, else a line every --log_every steps; errors and warnings go to `err`.
// Interruption: when *stop_requested reads true after a step (train_main sets it on the first
// SIGINT or SIGTERM), the run checkpoints that step, writes its loss curve, names the checkpoint
// and the --resume flag that continues it on `err`, and returns kTrainExitInterrupted.
#pragma once

#include <atomic>
#include <ostream>
#include <string>
#include <vector>

namespace mambabev {

inline constexpr int kTrainExitOk = 0;
inline constexpr int kTrainExitFailure = 1;   // training stopped: bad data, skipped steps, I/O
inline constexpr int kTrainExitBadInput = 2;  // usage error, invalid flags or scenes
inline constexpr int kTrainExitInterrupted = 3;  // stopped on request after a checkpoint

// `args` excludes the program name. `terminal`: `out` is a terminal (progress in place).
// `stop_requested` (may be null: never) is read once after every step, from this thread; it may
// be set from any thread or a signal handler.
int RunTrainCli(const std::vector<std::string>& args, std::ostream& out, std::ostream& err,
                bool terminal, const std::atomic<bool>* stop_requested = nullptr);

}  // namespace mambabev
