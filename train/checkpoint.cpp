#include "train/checkpoint.h"

#include <filesystem>
#include <fstream>
#include <map>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "model/core/config_json.h"
#include "model/core/safetensors.h"
#include "model/core/weights.h"

namespace mambabev {
namespace {

constexpr char kModelFile[] = "model.safetensors";
constexpr char kTrainerFile[] = "trainer.safetensors";
constexpr char kConfigFile[] = "config.json";

std::map<std::string, std::string> StateMetadata(const TrainerState& s) {
  return {{"iteration", std::to_string(s.iteration)},
          {"seed", std::to_string(s.seed)},
          {"batch", std::to_string(s.batch)},
          {"queue_length", std::to_string(s.queue_length)},
          {"queue_latest", std::to_string(s.queue_latest)},
          {"skipped_steps", std::to_string(s.skipped_steps)}};
}

template <typename T>
absl::Status ReadEntry(const std::map<std::string, std::string>& metadata, const std::string& key,
                       const std::string& file, T* value) {
  const auto it = metadata.find(key);
  if (it == metadata.end() || !absl::SimpleAtoi(it->second, value)) {
    return absl::FailedPreconditionError(
        absl::StrCat(file, ": metadata \"", key, "\" missing or not an integer"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status SaveCheckpoint(const std::string& dir, const torch::nn::Module& model,
                            const ModelConfig& config, const TrainingOptimizer& optimizer,
                            const TrainerState& state) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return absl::InternalError(absl::StrCat("cannot create ", dir, ": ", ec.message()));
  const std::string config_json = ConfigToJson(config).dump(/*indent=*/2);
  try {
    SaveModule(model, dir + "/" + kModelFile,
               {{"model_config", config_json}, {"iteration", std::to_string(state.iteration)}});
    WriteSafetensors(dir + "/" + kTrainerFile, optimizer.StateTensors(), StateMetadata(state));
  } catch (const WeightsError& e) {
    return absl::InternalError(e.what());
  }
  std::ofstream out(dir + "/" + kConfigFile);
  out << config_json << "\n";
  if (!out) return absl::InternalError(absl::StrCat("cannot write ", dir, "/", kConfigFile));
  return absl::OkStatus();
}

absl::StatusOr<TrainerState> LoadCheckpoint(const std::string& dir, torch::nn::Module& model,
                                            TrainingOptimizer& optimizer) {
  const std::string model_path = dir + "/" + kModelFile;
  const std::string trainer_path = dir + "/" + kTrainerFile;
  for (const std::string& path : {model_path, trainer_path}) {
    if (!std::filesystem::exists(path))
      return absl::NotFoundError(absl::StrCat("checkpoint file not found: ", path));
  }
  std::map<std::string, std::string> metadata;
  std::map<std::string, torch::Tensor> state_tensors;
  try {
    const LoadReport report = LoadModule(model, model_path);
    if (!report.ok()) return absl::FailedPreconditionError(report.ToString());
    state_tensors = ReadSafetensors(trainer_path, &metadata);
  } catch (const WeightsError& e) {
    return absl::FailedPreconditionError(e.what());
  }
  TrainerState state;
  for (const auto& [key, field] : std::initializer_list<std::pair<const char*, int64_t*>>{
           {"iteration", &state.iteration},
           {"batch", &state.batch},
           {"queue_length", &state.queue_length},
           {"skipped_steps", &state.skipped_steps}}) {
    if (absl::Status s = ReadEntry(metadata, key, trainer_path, field); !s.ok()) return s;
  }
  if (absl::Status s = ReadEntry(metadata, "seed", trainer_path, &state.seed); !s.ok()) return s;
  if (metadata.count("queue_latest")) {
    if (absl::Status s = ReadEntry(metadata, "queue_latest", trainer_path, &state.queue_latest);
        !s.ok())
      return s;
  }
  if (absl::Status s = optimizer.LoadStateTensors(state_tensors); !s.ok()) {
    return absl::FailedPreconditionError(absl::StrCat(trainer_path, ": ", s.message()));
  }
  return state;
}

}  // namespace mambabev
