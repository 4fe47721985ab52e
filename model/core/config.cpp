#include "model/core/config.h"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace mambabev {
namespace {

[[noreturn]] void Fail(const std::string& field, const std::string& rule, const std::string& was) {
  throw ConfigError(field + " " + rule + "; was " + was);
}

void RequirePositive(const std::string& field, int64_t value) {
  if (value <= 0) Fail(field, "must be positive", std::to_string(value));
}

void RequireOneOf(const std::string& field, int64_t value, std::initializer_list<int64_t> allowed) {
  if (std::find(allowed.begin(), allowed.end(), value) != allowed.end()) return;
  std::ostringstream rule;
  rule << "must be one of {";
  bool first = true;
  for (int64_t a : allowed) {
    rule << (first ? "" : ", ") << a;
    first = false;
  }
  rule << "}";
  Fail(field, rule.str(), std::to_string(value));
}

void RequireMultiple(const std::string& field, int64_t value, int64_t of) {
  if (value % of != 0) Fail(field, "must be a multiple of " + std::to_string(of), std::to_string(value));
}

}  // namespace

void ModelConfig::Validate() const {
  if (name.empty()) Fail("name", "must not be empty", "\"\"");
  RequirePositive("num_cameras", num_cameras);
  RequirePositive("image_height", image_height);
  RequirePositive("image_width", image_width);
  RequireMultiple("image_height", image_height, 32);
  RequireMultiple("image_width", image_width, 32);
  RequirePositive("content_height", content_height);
  RequirePositive("content_width", content_width);
  if (content_height > image_height)
    Fail("content_height", "must not exceed image_height (" + std::to_string(image_height) + ")",
         std::to_string(content_height));
  if (content_width > image_width)
    Fail("content_width", "must not exceed image_width (" + std::to_string(image_width) + ")",
         std::to_string(content_width));
  for (int i = 0; i < 3; ++i)
    if (!(image_std[i] > 0.0f))
      Fail("image_std[" + std::to_string(i) + "]", "must be positive", std::to_string(image_std[i]));

  RequireOneOf("backbone_depth", backbone_depth, {18, 34, 50, 101});
  if (backbone_out_stages.empty()) Fail("backbone_out_stages", "must not be empty", "[]");
  for (size_t i = 0; i < backbone_out_stages.size(); ++i) {
    const int64_t s = backbone_out_stages[i];
    if (s < 1 || s > 4) Fail("backbone_out_stages", "entries must be in 1..4", std::to_string(s));
    if (i > 0 && s <= backbone_out_stages[i - 1])
      Fail("backbone_out_stages", "must be strictly increasing", std::to_string(s));
  }
  if (fpn_levels < static_cast<int64_t>(backbone_out_stages.size()))
    Fail("fpn_levels", "must be at least the number of backbone_out_stages (" +
                           std::to_string(backbone_out_stages.size()) + ")",
         std::to_string(fpn_levels));

  RequirePositive("embed_dims", embed_dims);
  RequirePositive("ffn_dims", ffn_dims);
  RequirePositive("bev_h", bev_h);
  RequirePositive("bev_w", bev_w);
  for (int i = 0; i < 3; ++i)
    if (!(pc_range[i + 3] > pc_range[i]))
      Fail("pc_range", "max must exceed min on every axis", "axis " + std::to_string(i));
  RequirePositive("encoder_layers", encoder_layers);
  RequirePositive("pillar_points", pillar_points);
  RequirePositive("sca_heads", sca_heads);
  RequirePositive("sca_points", sca_points);
  RequireMultiple("embed_dims", embed_dims, sca_heads);
  RequireMultiple("sca_points", sca_points, pillar_points);
  if (dropout < 0.0f || dropout >= 1.0f) Fail("dropout", "must be in [0, 1)", std::to_string(dropout));

  double norm2 = 0.0;
  for (int i = 0; i < 4; ++i) norm2 += double(lidar_to_ego_rotation[i]) * lidar_to_ego_rotation[i];
  if (!(std::fabs(norm2 - 1.0) < 1e-4))
    Fail("lidar_to_ego_rotation", "must be a unit quaternion (w, x, y, z)",
         "norm^2 " + std::to_string(norm2));
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(lidar_to_ego_translation[i]))
      Fail("lidar_to_ego_translation[" + std::to_string(i) + "]", "must be finite",
           std::to_string(lidar_to_ego_translation[i]));

  RequirePositive("tsa_heads", tsa_heads);
  RequirePositive("tsa_points", tsa_points);
  RequireMultiple("embed_dims", embed_dims, tsa_heads);
  if (alignment == PrevBevAlignment::kBevFormer &&
      !(temporal_fusion && temporal_module == TemporalModule::kSelfAttention))
    Fail("alignment", "bevformer needs temporal_fusion tsa (it shifts the temporal "
                      "self-attention's reference points)", "bevformer");
  for (int i = 0; i < 2; ++i)
    if (!std::isfinite(rotate_center[i]))
      Fail("rotate_center[" + std::to_string(i) + "]", "must be finite",
           std::to_string(rotate_center[i]));

  RequireOneOf("fusion_window", fusion_window, {3, 5});
  RequireOneOf("scan_directions", scan_directions, {1, 4});
  RequirePositive("temporal_mamba_dim", temporal_mamba_dim);
  if (temporal_dropout < 0.0f || temporal_dropout >= 1.0f)
    Fail("temporal_dropout", "must be in [0, 1)", std::to_string(temporal_dropout));
  RequirePositive("mamba.d_state", mamba.d_state);
  RequirePositive("mamba.d_conv", mamba.d_conv);
  RequirePositive("mamba.expand", mamba.expand);
  RequirePositive("mamba.headdim", mamba.headdim);
  RequirePositive("mamba.ngroups", mamba.ngroups);
  RequirePositive("mamba.chunk_size", mamba.chunk_size);
  for (int64_t d_model : {temporal_mamba_dim, embed_dims}) {
    const int64_t d_inner = mamba.expand * d_model;
    if (d_inner % mamba.headdim != 0)
      Fail("mamba.headdim", "must divide expand * d_model (" + std::to_string(d_inner) + ")",
           std::to_string(mamba.headdim));
    if ((d_inner / mamba.headdim) % mamba.ngroups != 0)
      Fail("mamba.ngroups", "must divide the number of heads", std::to_string(mamba.ngroups));
  }

  RequirePositive("decoder_layers", decoder_layers);
  RequirePositive("num_queries", num_queries);
  if (num_classes != static_cast<int64_t>(ClassNames().size()))
    Fail("num_classes", "must be " + std::to_string(ClassNames().size()) + " (nuScenes classes)",
         std::to_string(num_classes));
  RequirePositive("decoder_heads", decoder_heads);
  RequireMultiple("embed_dims", embed_dims, decoder_heads);
  RequirePositive("decoder_points", decoder_points);
  RequirePositive("max_detections", max_detections);
  if (max_detections > num_queries * num_classes)
    Fail("max_detections", "must not exceed num_queries * num_classes", std::to_string(max_detections));
  if (code_size != 10) Fail("code_size", "must be 10", std::to_string(code_size));

  RequirePositive("motion_modes", motion_modes);
  RequirePositive("future_steps", future_steps);
  if (!(future_step_s > 0.0f)) Fail("future_step_s", "must be positive", std::to_string(future_step_s));
}

namespace {

constexpr const char kEndToEndSuffix[] = "-e2e";

ModelConfig DetectionPreset(const std::string& name);

// BEVFormer's projects/configs/bevformer/bevformer_{tiny,small,base}.py: the tiny and base
// presets' sizes (small: R101, 150 x 150 BEV, 3 encoder layers, the C5 level of a 1280 x 720
// image, caffe normalisation), with BEVFormer's temporal self-attention (8 heads, 4 points, one
// level) and alignment, mmcv's decoder self-attention, and spatial cross-attention without the
// BEV positional encoding. rotate_center stays BEVFormer's default (100, 100) in all three.
ModelConfig BevFormerPreset(const std::string& name) {
  ModelConfig c = DetectionPreset(name == "bevformer-tiny" ? "tiny" : "base");
  c.name = name;
  c.temporal_module = TemporalModule::kSelfAttention;
  c.alignment = PrevBevAlignment::kBevFormer;
  c.query_interaction = QueryInteraction::kSelfAttention;
  c.sca_query_pos = false;
  c.bev_frame = BevFrame::kLidar;
  c.can_bus_layout = CanBusLayout::kBevFormer;
  if (name == "bevformer-small") {
    c.image_height = 736;
    c.image_width = 1280;
    c.content_height = 720;
    c.content_width = 1280;
    c.backbone_out_stages = {4};
    c.fpn_levels = 1;
    c.bev_h = 150;
    c.bev_w = 150;
    c.encoder_layers = 3;
  }
  return c;
}

ModelConfig DetectionPreset(const std::string& name) {
  ModelConfig c;  // defaults are the tiny preset
  if (name == "tiny") return c;
  if (name == "base") {
    c.name = "base";
    c.image_height = 928;
    c.image_width = 1600;
    c.content_height = 900;
    c.content_width = 1600;
    c.image_mean = {103.53f, 116.28f, 123.675f};
    c.image_std = {1.0f, 1.0f, 1.0f};
    c.image_bgr = true;
    c.backbone_depth = 101;
    c.backbone_out_stages = {2, 3, 4};
    c.fpn_levels = 4;
    c.bev_h = 200;
    c.bev_w = 200;
    c.encoder_layers = 6;
    return c;
  }
  if (name == "small") {
    c.name = "small";
    c.image_height = 128;
    c.image_width = 224;
    c.content_height = 126;
    c.content_width = 224;
    c.backbone_depth = 18;
    c.backbone_out_stages = {3};
    c.fpn_levels = 1;
    c.embed_dims = 64;
    c.ffn_dims = 128;
    c.bev_h = 20;
    c.bev_w = 20;
    c.encoder_layers = 1;
    c.sca_heads = 4;
    c.sca_points = 4;
    c.temporal_mamba_dim = 64;
    c.mamba.d_state = 16;
    c.mamba.headdim = 32;
    c.mamba.chunk_size = 64;
    c.decoder_layers = 2;
    c.num_queries = 100;
    c.decoder_heads = 4;
    c.max_detections = 100;
    return c;
  }
  if (name == "bevformer-tiny" || name == "bevformer-small" || name == "bevformer-base")
    return BevFormerPreset(name);
  std::string known;
  for (const std::string& n : PresetNames()) known += (known.empty() ? "" : ", ") + n;
  throw ConfigError("preset must be one of {" + known + "}; was \"" + name + "\"");
}

}  // namespace

ModelConfig Preset(const std::string& name) {
  const size_t suffix = sizeof(kEndToEndSuffix) - 1;
  if (name.size() > suffix && name.compare(name.size() - suffix, suffix, kEndToEndSuffix) == 0) {
    ModelConfig c = DetectionPreset(name.substr(0, name.size() - suffix));
    c.name = name;
    c.motion_head = true;
    c.planning_head = true;
    return c;
  }
  return DetectionPreset(name);
}

std::vector<std::string> PresetNames() {
  return {"tiny",     "base",     "small", "tiny-e2e", "base-e2e", "small-e2e",
          "bevformer-tiny", "bevformer-small", "bevformer-base"};
}

const std::vector<std::string>& ClassNames() {
  static const std::vector<std::string> kNames = {
      "car",     "truck",      "construction_vehicle", "bus",        "trailer",
      "barrier", "motorcycle", "bicycle",              "pedestrian", "traffic_cone"};
  return kNames;
}

}  // namespace mambabev
