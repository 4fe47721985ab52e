// What clients and operators learn about the served model (the ModelInfo RPC, the start-up
// summary): preset, classes, BEV grid, cameras, input size and the identity of its weights.
//
// Threading: plain value type.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "model/core/config.h"

namespace mambabev::server {

struct ModelInfo {
  // ModelConfig::name: a preset's ("small"), or a config file's own; the built-in trained model
  // (model/default/config.json) is "small-stride8-bev50".
  std::string preset;
  std::vector<std::string> class_names;  // the model's output order
  int64_t bev_h = 0;                     // cells along y
  int64_t bev_w = 0;                     // cells along x
  std::array<float, 6> pc_range{};       // x_min, y_min, z_min, x_max, y_max, z_max (m)
  float cell_size_x_m = 0.0f;
  float cell_size_y_m = 0.0f;
  int64_t embed_dims = 0;
  std::vector<std::string> camera_names;  // the order frames must follow
  int64_t content_width = 0;             // resized image content (pixels)
  int64_t content_height = 0;
  int64_t image_width = 0;               // padded model input (pixels)
  int64_t image_height = 0;
  int64_t max_detections = 0;
  // SHA-256 of the weights file (64 hex digits), or "random-init:seed=N" for seeded random weights.
  std::string weights_identity;
  int64_t bev_state_bytes_fp32 = 0;      // one session's BEV map in float32
  bool motion_head = false;              // forecasts can be asked for
  bool planning_head = false;            // plans can be asked for
  int64_t motion_modes = 0;              // forecasts per detection (0 without the motion head)
  int64_t future_steps = 0;              // points per forecast / plan (0 without either head)
  int64_t future_step_us = 0;            // their spacing, microseconds
};

// Fills ModelInfo from a validated config. camera_names.size() should equal config.num_cameras.
ModelInfo MakeModelInfo(const ModelConfig& config, const std::vector<std::string>& camera_names,
                        const std::string& weights_identity);

}  // namespace mambabev::server
