#include "server/core/model_loader.h"

#include <torch/torch.h>

#include <fstream>

#include "absl/strings/str_cat.h"
#include "model/core/config_json.h"
#include "model/core/weights.h"

namespace mambabev::server {

namespace {

bool Readable(const std::string& path) { return std::ifstream(path).good(); }

absl::StatusOr<ModelConfig> LoadConfig(const ModelLoaderOptions& options) {
  if (!options.config_path.empty() && !Readable(options.config_path)) {
    return absl::NotFoundError(absl::StrCat("config file ", options.config_path, " cannot be read"));
  }
  try {
    ModelConfig config =
        options.config_path.empty() ? Preset(options.preset) : ConfigFromFile(options.config_path);
    config.Validate();
    return config;
  } catch (const ConfigError& e) {
    return absl::InvalidArgumentError(e.what());
  }
}

}  // namespace

std::string DefaultModelDir() { return MAMBABEV_DEFAULT_MODEL_DIR; }

// `requested` with a model directory resolved into its config and weights paths.
ModelLoaderOptions ResolveModelDir(const ModelLoaderOptions& requested) {
  ModelLoaderOptions options = requested;
  if (!options.model_dir.empty()) {
    options.config_path = options.model_dir + "/config.json";
    options.weights_path = options.model_dir + "/model.safetensors";
  }
  return options;
}

absl::StatusOr<ModelConfig> LoadModelConfig(const ModelLoaderOptions& options) {
  return LoadConfig(ResolveModelDir(options));
}

absl::StatusOr<LoadedModel> LoadModel(const ModelLoaderOptions& requested) {
  const ModelLoaderOptions options = ResolveModelDir(requested);
  absl::StatusOr<ModelConfig> config = LoadConfig(options);
  if (!config.ok()) return config.status();
  if (!options.weights_path.empty() && !Readable(options.weights_path)) {
    return absl::NotFoundError(absl::StrCat("weights file ", options.weights_path, " cannot be read"));
  }
  LoadedModel out;
  out.config = *config;
  try {
    torch::manual_seed(options.seed);
    out.network = MambaBEV(out.config);
    if (options.weights_path.empty()) {
      out.weights_identity = absl::StrCat("random-init:seed=", options.seed);
    } else {
      const LoadReport report = LoadModule(*out.network, options.weights_path);
      if (!report.ok()) return absl::FailedPreconditionError(report.ToString());
      out.weights_identity = FileSha256(options.weights_path);
    }
    out.network->eval();
    out.network->PrepareForInference();
  } catch (const WeightsError& e) {
    return absl::FailedPreconditionError(e.what());
  } catch (const ConfigError& e) {
    return absl::InvalidArgumentError(e.what());
  }
  return out;
}

}  // namespace mambabev::server
