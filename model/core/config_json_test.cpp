#include "model/core/config_json.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <limits>
#include <string>

namespace mambabev {
namespace {

using Json = nlohmann::ordered_json;

Json Parse(const std::string& text) { return ParseStrictJson<Json>(text); }

#define EXPECT_CONTAINS(text, part) \
  EXPECT_NE(std::string(text).find(part), std::string::npos) << "in: " << (text)

// Field-by-field equality; ConfigJsonTest.WritesEveryFieldInOrder keeps this list complete.
void ExpectSameConfig(const ModelConfig& a, const ModelConfig& b) {
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.num_cameras, b.num_cameras);
  EXPECT_EQ(a.image_height, b.image_height);
  EXPECT_EQ(a.image_width, b.image_width);
  EXPECT_EQ(a.content_height, b.content_height);
  EXPECT_EQ(a.content_width, b.content_width);
  EXPECT_EQ(a.image_mean, b.image_mean);
  EXPECT_EQ(a.image_std, b.image_std);
  EXPECT_EQ(a.image_bgr, b.image_bgr);
  EXPECT_EQ(a.backbone_depth, b.backbone_depth);
  EXPECT_EQ(a.backbone_out_stages, b.backbone_out_stages);
  EXPECT_EQ(a.fpn_levels, b.fpn_levels);
  EXPECT_EQ(a.embed_dims, b.embed_dims);
  EXPECT_EQ(a.ffn_dims, b.ffn_dims);
  EXPECT_EQ(a.bev_h, b.bev_h);
  EXPECT_EQ(a.bev_w, b.bev_w);
  EXPECT_EQ(a.pc_range, b.pc_range);
  EXPECT_EQ(a.encoder_layers, b.encoder_layers);
  EXPECT_EQ(a.pillar_points, b.pillar_points);
  EXPECT_EQ(a.sca_heads, b.sca_heads);
  EXPECT_EQ(a.sca_points, b.sca_points);
  EXPECT_EQ(a.sca_query_pos, b.sca_query_pos);
  EXPECT_EQ(a.dropout, b.dropout);
  EXPECT_EQ(a.bev_frame, b.bev_frame);
  EXPECT_EQ(a.lidar_to_ego_translation, b.lidar_to_ego_translation);
  EXPECT_EQ(a.lidar_to_ego_rotation, b.lidar_to_ego_rotation);
  EXPECT_EQ(a.can_bus_layout, b.can_bus_layout);
  EXPECT_EQ(a.temporal_fusion, b.temporal_fusion);
  if (a.temporal_fusion) {
    EXPECT_EQ(a.temporal_module, b.temporal_module);
  }
  EXPECT_EQ(a.alignment, b.alignment);
  EXPECT_EQ(a.rotate_center, b.rotate_center);
  EXPECT_EQ(a.tsa_heads, b.tsa_heads);
  EXPECT_EQ(a.tsa_points, b.tsa_points);
  EXPECT_EQ(a.fusion, b.fusion);
  EXPECT_EQ(a.fusion_window, b.fusion_window);
  EXPECT_EQ(a.scan_directions, b.scan_directions);
  EXPECT_EQ(a.temporal_mamba_dim, b.temporal_mamba_dim);
  EXPECT_EQ(a.temporal_dropout, b.temporal_dropout);
  EXPECT_EQ(a.mamba.d_state, b.mamba.d_state);
  EXPECT_EQ(a.mamba.d_conv, b.mamba.d_conv);
  EXPECT_EQ(a.mamba.expand, b.mamba.expand);
  EXPECT_EQ(a.mamba.headdim, b.mamba.headdim);
  EXPECT_EQ(a.mamba.ngroups, b.mamba.ngroups);
  EXPECT_EQ(a.mamba.chunk_size, b.mamba.chunk_size);
  EXPECT_EQ(a.mamba.scan, b.mamba.scan);
  EXPECT_EQ(a.decoder_layers, b.decoder_layers);
  EXPECT_EQ(a.num_queries, b.num_queries);
  EXPECT_EQ(a.num_classes, b.num_classes);
  EXPECT_EQ(a.query_interaction, b.query_interaction);
  EXPECT_EQ(a.decoder_heads, b.decoder_heads);
  EXPECT_EQ(a.decoder_points, b.decoder_points);
  EXPECT_EQ(a.max_detections, b.max_detections);
  EXPECT_EQ(a.post_center_range, b.post_center_range);
  EXPECT_EQ(a.code_size, b.code_size);
  EXPECT_EQ(a.motion_head, b.motion_head);
  EXPECT_EQ(a.planning_head, b.planning_head);
  EXPECT_EQ(a.motion_modes, b.motion_modes);
  EXPECT_EQ(a.future_steps, b.future_steps);
  EXPECT_EQ(a.future_step_s, b.future_step_s);
}

// A valid config in which every field differs from the tiny preset.
ModelConfig EveryFieldChanged() {
  ModelConfig c;
  c.name = "custom";
  c.num_cameras = 5;
  c.image_height = 256;
  c.image_width = 416;
  c.content_height = 250;
  c.content_width = 400;
  c.image_mean = {1.5f, 2.25f, 0.1f};
  c.image_std = {3.0f, 0.3f, 7.125f};
  c.image_bgr = true;
  c.backbone_depth = 34;
  c.backbone_out_stages = {2, 4};
  c.fpn_levels = 3;
  c.embed_dims = 128;
  c.ffn_dims = 384;
  c.bev_h = 30;
  c.bev_w = 40;
  c.pc_range = {-40.5f, -30.25f, -4.0f, 40.5f, 30.25f, 2.0f};
  c.encoder_layers = 2;
  c.pillar_points = 2;
  c.sca_heads = 4;
  c.sca_points = 6;
  c.sca_query_pos = false;
  c.dropout = 0.2f;
  c.bev_frame = BevFrame::kLidar;
  c.lidar_to_ego_translation = {1.5f, -0.25f, 2.0f};
  c.lidar_to_ego_rotation = {0.6f, 0.0f, 0.0f, 0.8f};
  c.can_bus_layout = CanBusLayout::kBevFormer;
  c.temporal_fusion = true;  // the default; "none" is read and written in TemporalFusionSpellings
  c.temporal_module = TemporalModule::kSelfAttention;
  c.alignment = PrevBevAlignment::kBevFormer;
  c.rotate_center = {20.5f, 12.0f};
  c.tsa_heads = 4;
  c.tsa_points = 2;
  c.fusion = FusionBlock::kConcat;
  c.fusion_window = 5;
  c.scan_directions = 1;
  c.temporal_mamba_dim = 96;
  c.temporal_dropout = 0.5f;
  c.mamba.d_state = 32;
  c.mamba.d_conv = 3;
  c.mamba.expand = 3;
  c.mamba.headdim = 32;
  c.mamba.ngroups = 3;
  c.mamba.chunk_size = 128;
  c.mamba.scan = ScanPath::kChunked;
  c.decoder_layers = 3;
  c.num_queries = 50;
  c.num_classes = 10;  // fixed by Validate()
  c.query_interaction = QueryInteraction::kSelfAttention;
  c.decoder_heads = 2;
  c.decoder_points = 6;
  c.max_detections = 40;
  c.post_center_range = {-50.0f, -45.0f, -8.0f, 50.0f, 45.0f, 8.0f};
  c.code_size = 10;  // fixed by Validate()
  c.motion_head = true;
  c.planning_head = true;
  c.motion_modes = 3;
  c.future_steps = 4;
  c.future_step_s = 0.25f;
  c.Validate();
  return c;
}

std::string ErrorOf(const std::string& text) {
  try {
    ConfigFromJson(Parse(text));
  } catch (const ConfigError& e) {
    return e.what();
  }
  ADD_FAILURE() << "accepted: " << text;
  return "";
}

TEST(ConfigJsonTest, EveryPresetRoundTrips) {
  for (const std::string& name : PresetNames()) {
    SCOPED_TRACE(name);
    const ModelConfig preset = Preset(name);
    const Json j = ConfigToJson(preset);
    ExpectSameConfig(ConfigFromJson(j), preset);
    ExpectSameConfig(ConfigFromJson(Parse(j.dump(2))), preset);  // through text
    EXPECT_EQ(ConfigToJson(ConfigFromJson(j)), j);
  }
}

TEST(ConfigJsonTest, EveryFieldRoundTrips) {
  const ModelConfig c = EveryFieldChanged();
  ExpectSameConfig(ConfigFromJson(Parse(ConfigToJson(c).dump())), c);
}

TEST(ConfigJsonTest, WritesEveryFieldInOrder) {
  const Json j = ConfigToJson(EveryFieldChanged());
  std::vector<std::string> keys;
  for (auto it = j.begin(); it != j.end(); ++it) keys.push_back(it.key());
  // clang-format off
  const std::vector<std::string> expected = {
      "name", "num_cameras", "image_height", "image_width", "content_height", "content_width",
      "image_mean", "image_std", "image_bgr", "backbone_depth", "backbone_out_stages",
      "fpn_levels", "embed_dims", "ffn_dims", "bev_h", "bev_w", "pc_range", "encoder_layers",
      "pillar_points", "sca_heads", "sca_points", "sca_query_pos", "dropout", "bev_frame",
      "lidar_to_ego_translation", "lidar_to_ego_rotation", "can_bus_layout", "temporal_fusion",
      "alignment", "rotate_center", "tsa_heads", "tsa_points", "fusion",
      "fusion_window", "scan_directions", "temporal_mamba_dim", "temporal_dropout", "mamba",
      "decoder_layers", "num_queries", "num_classes", "query_interaction", "decoder_heads",
      "decoder_points", "max_detections", "post_center_range", "code_size", "motion_head",
      "planning_head", "motion_modes", "future_steps", "future_step_s"};
  // clang-format on
  EXPECT_EQ(keys, expected);
  EXPECT_EQ(j.at("mamba").dump(),
            R"({"d_state":32,"d_conv":3,"expand":3,"headdim":32,"ngroups":3,"chunk_size":128,)"
            R"("scan":"chunked"})");
  EXPECT_EQ(j.at("fusion").get<std::string>(), "concat");
  EXPECT_EQ(j.at("query_interaction").get<std::string>(), "self_attention");
  EXPECT_EQ(j.at("temporal_fusion").get<std::string>(), "tsa");
  EXPECT_EQ(j.at("alignment").get<std::string>(), "bevformer");
  EXPECT_EQ(j.at("rotate_center").dump(), "[20.5,12.0]");
  EXPECT_EQ(j.at("bev_frame").get<std::string>(), "lidar");
  EXPECT_EQ(j.at("can_bus_layout").get<std::string>(), "bevformer");
  EXPECT_EQ(j.at("lidar_to_ego_rotation").dump(), "[0.6,0.0,0.0,0.8]");
  EXPECT_EQ(j.at("dropout").dump(), "0.2");  // shortest form of 0.2f
  EXPECT_EQ(j.at("image_mean").dump(), "[1.5,2.25,0.1]");
  EXPECT_EQ(j.at("pc_range").dump(), "[-40.5,-30.25,-4.0,40.5,30.25,2.0]");  // floats stay floats
}

TEST(ConfigJsonTest, TemporalFusionSpellings) {
  const auto read = [](const std::string& value) {
    return ConfigFromJson(Parse(R"({"preset": "small", "temporal_fusion": )" + value + "}"));
  };
  EXPECT_FALSE(read(R"("none")").temporal_fusion);
  EXPECT_FALSE(read("false").temporal_fusion);
  EXPECT_TRUE(read("true").temporal_fusion);
  EXPECT_EQ(read("true").temporal_module, TemporalModule::kMamba);
  EXPECT_EQ(read(R"("mamba")").temporal_module, TemporalModule::kMamba);
  const ModelConfig tsa = read(R"("tsa")");
  EXPECT_TRUE(tsa.temporal_fusion);
  EXPECT_EQ(tsa.temporal_module, TemporalModule::kSelfAttention);
  EXPECT_EQ(ConfigToJson(tsa).at("temporal_fusion").get<std::string>(), "tsa");
  ModelConfig off = Preset("small");
  off.temporal_fusion = false;
  EXPECT_EQ(ConfigToJson(off).at("temporal_fusion").get<std::string>(), "none");
  EXPECT_EQ(ErrorOf(R"({"temporal_fusion": "lstm"})"),
            R"(temporal_fusion: expected one of {none, mamba, tsa} (or a bool), got "lstm")");
  EXPECT_EQ(ErrorOf(R"({"temporal_fusion": 1})"),
            "temporal_fusion: expected one of {none, mamba, tsa} (or a bool), got integer");
}

TEST(ConfigJsonTest, BevFormerAlignmentNeedsTemporalSelfAttention) {
  EXPECT_EQ(ErrorOf(R"({"alignment": "bevformer"})"),
            "alignment bevformer needs temporal_fusion tsa (it shifts the temporal self-attention's "
            "reference points); was bevformer");
  EXPECT_EQ(ConfigFromJson(Parse(R"({"temporal_fusion": "tsa", "alignment": "bevformer"})")).alignment,
            PrevBevAlignment::kBevFormer);
}

TEST(ConfigJsonTest, RefusesToWriteANonFiniteFloat) {
  ModelConfig c;
  c.dropout = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(ConfigToJson(c), ConfigError);
  c.dropout = 0.1f;
  c.image_std[2] = std::numeric_limits<float>::infinity();
  try {
    ConfigToJson(c);
    FAIL() << "wrote infinity";
  } catch (const ConfigError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("image_std: cannot write a non-finite number", 0), 0u)
        << e.what();
  }
}

TEST(ConfigJsonTest, PresetIsTheBaseAndFieldsOverride) {
  const ModelConfig c = ConfigFromJson(Parse(R"({
    "preset": "small", "bev_h": 10, "bev_w": 12, "dropout": 0,
    "fusion": "concat", "mamba": {"d_state": 8, "scan": "sequential"}})"));
  const ModelConfig small = Preset("small");
  EXPECT_EQ(c.name, "small");
  EXPECT_EQ(c.bev_h, 10);
  EXPECT_EQ(c.bev_w, 12);
  EXPECT_EQ(c.dropout, 0.0f);
  EXPECT_EQ(c.fusion, FusionBlock::kConcat);
  EXPECT_EQ(c.mamba.d_state, 8);
  EXPECT_EQ(c.mamba.scan, ScanPath::kSequential);
  EXPECT_EQ(c.mamba.headdim, small.mamba.headdim);
  EXPECT_EQ(c.embed_dims, small.embed_dims);
  EXPECT_EQ(ConfigFromJson(Parse("{}")).bev_h, Preset("tiny").bev_h);
  EXPECT_EQ(ConfigFromJson(Parse(R"({"preset": "base", "name": "mine"})")).name, "mine");
}

TEST(ConfigTest, EndToEndPresetsAreTheDetectionPresetsWithBothHeads) {
  for (const std::string name : {"tiny", "base", "small"}) {
    SCOPED_TRACE(name);
    const ModelConfig detection = Preset(name);
    ModelConfig e2e = Preset(name + std::string("-e2e"));
    EXPECT_FALSE(detection.motion_head || detection.planning_head);
    EXPECT_TRUE(e2e.motion_head && e2e.planning_head);
    EXPECT_EQ(e2e.name, name + std::string("-e2e"));
    e2e.name = detection.name;
    e2e.motion_head = e2e.planning_head = false;
    ExpectSameConfig(e2e, detection);
  }
  EXPECT_THROW(Preset("small-e2e-e2e"), ConfigError);
  EXPECT_THROW(Preset("-e2e"), ConfigError);
  EXPECT_EQ(Preset("tiny").motion_agents(), 300);   // max_detections < num_queries
  EXPECT_EQ(Preset("small").motion_agents(), 100);  // max_detections == num_queries
}

// BEVFormer's projects/configs/bevformer/bevformer_{tiny,small,base}.py.
TEST(ConfigTest, BevFormerPresetsHaveTheOfficialSizes) {
  struct Official {
    std::string name;
    int64_t bev, encoder_layers, depth, image_h, image_w, content_h, content_w, fpn_levels;
    std::vector<int64_t> stages;
    bool bgr;
  };
  for (const Official& o : {Official{"bevformer-tiny", 50, 3, 50, 480, 800, 450, 800, 1, {4}, false},
                            Official{"bevformer-small", 150, 3, 101, 736, 1280, 720, 1280, 1, {4}, true},
                            Official{"bevformer-base", 200, 6, 101, 928, 1600, 900, 1600, 4, {2, 3, 4}, true}}) {
    SCOPED_TRACE(o.name);
    const ModelConfig c = Preset(o.name);
    EXPECT_EQ(c.name, o.name);
    EXPECT_EQ(c.bev_h, o.bev);
    EXPECT_EQ(c.bev_w, o.bev);
    EXPECT_EQ(c.encoder_layers, o.encoder_layers);
    EXPECT_EQ(c.backbone_depth, o.depth);
    EXPECT_EQ(c.backbone_out_stages, o.stages);
    EXPECT_EQ(c.fpn_levels, o.fpn_levels);
    EXPECT_EQ(c.image_height, o.image_h);
    EXPECT_EQ(c.image_width, o.image_w);
    EXPECT_EQ(c.content_height, o.content_h);
    EXPECT_EQ(c.content_width, o.content_w);
    EXPECT_EQ(c.image_bgr, o.bgr);
    EXPECT_EQ(c.image_std[0], o.bgr ? 1.0f : 58.395f);
    EXPECT_EQ(c.embed_dims, 256);
    EXPECT_EQ(c.ffn_dims, 512);
    EXPECT_EQ(c.num_queries, 900);
    EXPECT_EQ(c.decoder_layers, 6);
    EXPECT_EQ(c.sca_points, 8);
    EXPECT_EQ(c.pillar_points, 4);
    EXPECT_TRUE(c.temporal_fusion);
    EXPECT_EQ(c.temporal_module, TemporalModule::kSelfAttention);
    EXPECT_EQ(c.tsa_heads, 8);
    EXPECT_EQ(c.tsa_points, 4);
    EXPECT_EQ(c.alignment, PrevBevAlignment::kBevFormer);
    EXPECT_EQ(c.rotate_center, (std::array<float, 2>{100.0f, 100.0f}));
    EXPECT_EQ(c.query_interaction, QueryInteraction::kSelfAttention);
    EXPECT_FALSE(c.sca_query_pos);
    EXPECT_EQ(c.pc_range, (std::array<float, 6>{-51.2f, -51.2f, -5.0f, 51.2f, 51.2f, 3.0f}));
  }
}

TEST(ConfigJsonTest, ErrorsNameTheFieldPath) {
  EXPECT_EQ(ErrorOf(R"({"bev_height": 50})"), "bev_height: unknown field");
  EXPECT_EQ(ErrorOf(R"({"mamba": {"d_sate": 16}})"), "mamba.d_sate: unknown field");
  EXPECT_EQ(ErrorOf(R"({"mamba": {"d_state": "16"}})"),
            "mamba.d_state: expected integer, got string");
  EXPECT_EQ(ErrorOf(R"({"bev_h": 50.0})"), "bev_h: expected integer, got number");
  EXPECT_EQ(ErrorOf(R"({"image_bgr": 1})"), "image_bgr: expected bool, got integer");
  EXPECT_EQ(ErrorOf(R"({"image_mean": [1, 2]})"),
            "image_mean: expected array of 3 numbers, got 2 elements");
  EXPECT_EQ(ErrorOf(R"({"image_mean": [1, "2", 3]})"),
            "image_mean[1]: expected number, got string");
  EXPECT_EQ(ErrorOf(R"({"backbone_out_stages": [3, 4.5]})"),
            "backbone_out_stages[1]: expected integer, got number");
  EXPECT_EQ(ErrorOf(R"({"fusion": "conv3"})"),
            "fusion: expected one of {conv, concat}, got \"conv3\"");
  EXPECT_EQ(ErrorOf(R"({"mamba": {"scan": 2}})"),
            "mamba.scan: expected one of {sequential, chunked, fused, auto}, got integer");
  EXPECT_EQ(ErrorOf(R"({"mamba": []})"), "mamba: expected object, got array");
  EXPECT_EQ(ErrorOf(R"({"dropout": 1e39})"),
            "dropout: expected a number within float range, got 1e+39");
  EXPECT_EQ(ErrorOf(R"({"preset": 3})"), "preset: expected string, got integer");
  EXPECT_CONTAINS(ErrorOf(R"({"preset": "huge"})"),
                  "preset must be one of {tiny, base, small, tiny-e2e, base-e2e, small-e2e, "
                  "bevformer-tiny, bevformer-small, bevformer-base}");
  EXPECT_EQ(ErrorOf("[]"), "config: expected object, got array");
  // Beyond int64: a double after ParseStrictJson, so not an integer field's value.
  EXPECT_EQ(ErrorOf(R"({"bev_h": 9223372036854775808})"), "bev_h: expected integer, got number");
  EXPECT_EQ(ErrorOf(R"({"bev_h": null})"), "bev_h: expected integer, got null");
}

TEST(ConfigJsonTest, InvalidValuesFailValidation) {
  EXPECT_CONTAINS(ErrorOf(R"({"bev_h": 0})"), "bev_h");
  EXPECT_CONTAINS(ErrorOf(R"({"mamba": {"headdim": 48}})"), "mamba.headdim");
  EXPECT_CONTAINS(ErrorOf(R"({"fusion_window": 4})"), "fusion_window");
  EXPECT_CONTAINS(ErrorOf(R"({"motion_modes": 0})"), "motion_modes must be positive");
  EXPECT_CONTAINS(ErrorOf(R"({"future_steps": -1})"), "future_steps must be positive");
  EXPECT_CONTAINS(ErrorOf(R"({"future_step_s": 0})"), "future_step_s must be positive");
}

class ConfigFileTest : public testing::Test {
 protected:
  std::string Write(const std::string& name, const std::string& text) {
    const std::string path =
        (std::filesystem::path(testing::TempDir()) / ("config_json_test_" + name)).string();
    std::ofstream(path) << text;
    return path;
  }
};

TEST_F(ConfigFileTest, LoadsAConfigFromDisk) {
  const std::string path = Write("small_ablation.json", R"({
  "preset": "small",
  "query_interaction": "self_attention",
  "scan_directions": 1,
  "pc_range": [-20, -20, -3, 20, 20, 1]
}
)");
  const ModelConfig c = ConfigFromFile(path);
  EXPECT_EQ(c.query_interaction, QueryInteraction::kSelfAttention);
  EXPECT_EQ(c.scan_directions, 1);
  EXPECT_FLOAT_EQ(c.cell_size_x(), 2.0f);
}

TEST_F(ConfigFileTest, ErrorsArePrefixedWithThePath) {
  const std::string malformed = Write("malformed.json", "{\n  \"bev_h\": 50,\n}\n");
  try {
    ConfigFromFile(malformed);
    FAIL() << "accepted";
  } catch (const ConfigError& e) {
    EXPECT_EQ(std::string(e.what()),
              malformed + ": line 3, column 1: syntax error while parsing object key - "
                          "unexpected '}'; expected string literal");
  }
  const std::string wrong = Write("wrong.json", R"({"mamba": {"d_state": "big"}})");
  try {
    ConfigFromFile(wrong);
    FAIL() << "accepted";
  } catch (const ConfigError& e) {
    EXPECT_EQ(std::string(e.what()), wrong + ": mamba.d_state: expected integer, got string");
  }
  EXPECT_THROW(ConfigFromFile(malformed + ".absent"), ConfigError);
  // A key given twice is refused, not silently the last one.
  const std::string duplicate = Write("duplicate.json", "{\"bev_h\": 50,\n \"bev_h\": 20}");
  try {
    ConfigFromFile(duplicate);
    FAIL() << "accepted";
  } catch (const ConfigError& e) {
    EXPECT_EQ(std::string(e.what()), duplicate + ": line 2, column 2: duplicate key \"bev_h\"");
  }
}

}  // namespace
}  // namespace mambabev
