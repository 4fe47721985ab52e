// Training checkpoints: a directory holding
//   model.safetensors    every parameter and buffer (SaveModule; the server loads it with
//                        --weights, with config.json as --config); metadata "model_config" (the
//                        config as JSON) and "iteration"
//   trainer.safetensors  the optimiser state (TrainingOptimizer::StateTensors) and, as metadata,
//                        the trainer state below
//   config.json          the model config (ConfigToJson)
// Files are written through WriteSafetensors (temporary file, then rename).
//
// Threading: one thread at a time per checkpoint directory.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <string>

#include "absl/status/statusor.h"
#include "model/core/config.h"
#include "train/training_optimizer.h"

namespace mambabev {

// Everything besides weights and optimiser moments that decides the next steps. Random draws of
// step i depend only on (seed, i) (see trainer.h), so these values are the whole RNG position.
struct TrainerState {
  int64_t iteration = 0;  // steps taken
  uint64_t seed = 0;
  int64_t batch = 1;
  int64_t queue_length = 3;
  // 1 when the queues were the latest frames (QueueChoice::kLatest), 0 for one left out at
  // random; checkpoints written before the choice existed read as 0, the only behaviour then.
  int64_t queue_latest = 0;
  int64_t skipped_steps = 0;
};

// Creates `dir` if needed and writes the three files. Internal naming the file on failure.
absl::Status SaveCheckpoint(const std::string& dir, const torch::nn::Module& model,
                            const ModelConfig& config, const TrainingOptimizer& optimizer,
                            const TrainerState& state);

// Loads model.safetensors strictly into `model` and the optimiser state into `optimizer`, and
// returns the trainer state. NotFound for a missing file, FailedPrecondition naming every
// mismatched tensor (LoadReport) or a bad state entry.
absl::StatusOr<TrainerState> LoadCheckpoint(const std::string& dir, torch::nn::Module& model,
                                            TrainingOptimizer& optimizer);

}  // namespace mambabev
