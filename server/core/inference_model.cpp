#include "server/core/inference_model.h"

namespace mambabev::server {

const char* ToString(StateLocation location) {
  return location == StateLocation::kHost ? "host" : "device";
}

std::optional<StateLocation> StateLocationFromName(const std::string& name) {
  if (name == "device") return StateLocation::kDevice;
  if (name == "host") return StateLocation::kHost;
  return std::nullopt;
}

}  // namespace mambabev::server
