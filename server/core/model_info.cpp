#include "server/core/model_info.h"

#include <cmath>

namespace mambabev::server {

ModelInfo MakeModelInfo(const ModelConfig& config, const std::vector<std::string>& camera_names,
                        const std::string& weights_identity) {
  ModelInfo info;
  info.preset = config.name;
  info.class_names = ClassNames();
  info.class_names.resize(static_cast<size_t>(config.num_classes));
  info.bev_h = config.bev_h;
  info.bev_w = config.bev_w;
  info.pc_range = config.pc_range;
  info.cell_size_x_m = config.cell_size_x();
  info.cell_size_y_m = config.cell_size_y();
  info.embed_dims = config.embed_dims;
  info.camera_names = camera_names;
  info.content_width = config.content_width;
  info.content_height = config.content_height;
  info.image_width = config.image_width;
  info.image_height = config.image_height;
  info.max_detections = config.max_detections;
  info.weights_identity = weights_identity;
  info.bev_state_bytes_fp32 = config.bev_h * config.bev_w * config.embed_dims * 4;
  info.motion_head = config.motion_head;
  info.planning_head = config.planning_head;
  info.motion_modes = config.motion_head ? config.motion_modes : 0;
  if (config.motion_head || config.planning_head) {
    info.future_steps = config.future_steps;
    info.future_step_us = std::llround(static_cast<double>(config.future_step_s) * 1e6);
  }
  return info;
}

}  // namespace mambabev::server
