// ModelConfig <-> JSON. A config file names a built-in preset as its base and overrides fields:
//
//   {"preset": "small", "bev_h": 32, "bev_w": 32, "fusion": "concat",
//    "mamba": {"d_state": 32, "scan": "chunked"}}
//
// Every ModelConfig field is accepted under its C++ name; nested Mamba2Config fields under
// "mamba". Enums are strings: fusion "conv" | "concat", query_interaction "mamba" |
// "self_attention", alignment "rigid" | "bevformer", mamba.scan "sequential" | "chunked" |
// "fused" | "auto". temporal_fusion and temporal_module are one field, temporal_fusion "none" |
// "mamba" | "tsa" (true and false, as files had it before, read as "mamba" and "none"). Integer fields need
// JSON integers; float fields accept any number; fixed-size arrays need exactly their length.
// Without "preset" the base is the default ModelConfig (the tiny preset).
//
// Errors throw ConfigError whose message starts with the field path (types are named as
// JsonTypeName does: a JSON integer is "integer", any other number "number"):
//   "mamba.d_state: expected integer, got string", "bev_height: unknown field",
//   "image_mean[1]: expected number, got string". The result is Validate()d, so an invalid
// value fails with Validate()'s message ("bev_h must be positive; was 0").
#pragma once

#include <string>

#include "model/core/config.h"
#include "model/core/strict_json.h"

namespace mambabev {

// `value` is best parsed with ParseStrictJson<nlohmann::ordered_json> (unknown fields are then
// reported in document order, duplicate keys refused).
ModelConfig ConfigFromJson(const nlohmann::ordered_json& value);

// Reads the file and parses it strictly (ParseStrictJson); errors are prefixed with the path
// ("cfg.json: line 3, column 1: syntax error while parsing object key - ..." for malformed JSON,
// "cfg.json: bev_h: expected integer, got string").
ModelConfig ConfigFromFile(const std::string& path);

// Every field, in declaration order, without "preset". Floats are written in their shortest
// decimal form (0.1f -> 0.1), so ConfigFromJson(ConfigToJson(c)) reproduces c exactly; a
// non-finite float throws ConfigError (JSON has no NaN). Text: ConfigToJson(c).dump(2).
nlohmann::ordered_json ConfigToJson(const ModelConfig& config);

}  // namespace mambabev
