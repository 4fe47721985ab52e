#include "server/core/server_core.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "base/status_macros.h"

namespace mambabev::server {

absl::StatusOr<std::unique_ptr<ServerCore>> ServerCore::Create(const ServerCoreOptions& options,
                                                               ServerObserver* observer, Clock* clock) {
  MAMBABEV_ASSIGN_OR_RETURN(LoadedModel loaded, LoadModel(options.model));
  const ModelConfig config = loaded.config;
  const std::string identity = loaded.weights_identity;
  MAMBABEV_ASSIGN_OR_RETURN(std::unique_ptr<MambaBevInferenceModel> model,
                            MambaBevInferenceModel::Create(std::move(loaded), options.runtime));
  return CreateWithModel(options, config, identity, std::move(model), observer, clock);
}

absl::StatusOr<std::unique_ptr<ServerCore>> ServerCore::CreateWithModel(
    const ServerCoreOptions& options, const ModelConfig& config, const std::string& weights_identity,
    std::unique_ptr<InferenceModel> model, ServerObserver* observer, Clock* clock) {
  if (static_cast<int64_t>(options.frames.camera_names.size()) != config.num_cameras) {
    return absl::InvalidArgumentError(absl::StrCat(
        "camera_names must name the model's ", config.num_cameras, " cameras; has ",
        options.frames.camera_names.size()));
  }
  FrameValidatorOptions frames = options.frames;
  frames.max_detections = static_cast<int>(config.max_detections);
  MAMBABEV_ASSIGN_OR_RETURN(FrameValidator validator, FrameValidator::Create(frames));
  PreprocessorOptions pre = PreprocessorOptions::FromModelConfig(config);
  pre.reduced_decode = options.reduced_decode;
  MAMBABEV_ASSIGN_OR_RETURN(Preprocessor preprocessor, Preprocessor::Create(pre));
  SessionStoreOptions sessions = options.sessions;
  sessions.bev_elements = config.bev_h * config.bev_w * config.embed_dims;

  std::unique_ptr<ServerCore> core(new ServerCore());
  core->info_ = MakeModelInfo(config, frames.camera_names, weights_identity);
  MAMBABEV_ASSIGN_OR_RETURN(core->sessions_, SessionStore::Create(sessions, clock, observer));
  MAMBABEV_ASSIGN_OR_RETURN(
      core->batcher_,
      Batcher::Create(options.batcher, std::move(validator), std::move(preprocessor),
                      std::move(model), core->sessions_.get(), observer, clock));
  return core;
}

}  // namespace mambabev::server
