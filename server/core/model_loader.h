// Builds the served MambaBEV: a model directory (a trained model: its config.json and
// model.safetensors, as mambabev-train's checkpoints hold them), or a preset or JSON config
// (model/core/config_json.h) with either strictly loaded safetensors weights or seeded random
// initialisation. The result is in eval mode with inference caches prepared.
//
// Threading: LoadModel may be called from any thread; the returned network belongs to the caller
// (one thread at a time, see model/mambabev.h).
#pragma once

#include <cstdint>
#include <string>

#include "absl/status/statusor.h"
#include "model/mambabev.h"

namespace mambabev::server {

// The built-in trained model's directory (model/default in the source tree; the CMake cache
// variable MAMBABEV_DEFAULT_MODEL_DIR).
std::string DefaultModelDir();

struct ModelLoaderOptions {
  // A model directory holding config.json and model.safetensors; when set, config_path and
  // weights_path are that directory's files and preset is ignored.
  std::string model_dir;
  // A built-in preset name (PresetNames()); used when config_path is empty.
  std::string preset = "small";
  // A JSON config file; takes precedence over preset.
  std::string config_path;
  // A safetensors file with every parameter and buffer (strict: nothing missing, unexpected or
  // mis-shaped). Empty: random initialisation drawn from `seed`.
  std::string weights_path;
  uint64_t seed = 0;
};

struct LoadedModel {
  ModelConfig config;
  MambaBEV network{nullptr};
  // FileSha256(weights_path), or "random-init:seed=N".
  std::string weights_identity;
};

// INVALID_ARGUMENT for a bad preset or config (the ConfigError message, naming the field);
// NOT_FOUND for an unreadable file; FAILED_PRECONDITION for weights that do not match the model
// (the message lists every missing, unexpected and mis-shaped tensor, LoadReport::ToString()).
absl::StatusOr<LoadedModel> LoadModel(const ModelLoaderOptions& options);

// The validated config LoadModel would build, without reading or building any weights: the same
// INVALID_ARGUMENT and NOT_FOUND errors for the config.
absl::StatusOr<ModelConfig> LoadModelConfig(const ModelLoaderOptions& options);

}  // namespace mambabev::server
