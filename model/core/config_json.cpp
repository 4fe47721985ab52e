#include "model/core/config_json.h"

#include <charconv>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iterator>
#include <limits>
#include <set>
#include <type_traits>
#include <utility>
#include <vector>

namespace mambabev {
namespace {

using Json = nlohmann::ordered_json;

// ---- The field list, shared by reader and writer ----------------------------------------------

template <typename Mamba, typename Visitor>
void VisitMambaFields(Mamba& m, Visitor& v) {
  v.Field("d_state", m.d_state);
  v.Field("d_conv", m.d_conv);
  v.Field("expand", m.expand);
  v.Field("headdim", m.headdim);
  v.Field("ngroups", m.ngroups);
  v.Field("chunk_size", m.chunk_size);
  v.Field("scan", m.scan);
}

template <typename Config, typename Visitor>
void VisitFields(Config& c, Visitor& v) {
  v.Field("name", c.name);
  v.Field("num_cameras", c.num_cameras);
  v.Field("image_height", c.image_height);
  v.Field("image_width", c.image_width);
  v.Field("content_height", c.content_height);
  v.Field("content_width", c.content_width);
  v.Field("image_mean", c.image_mean);
  v.Field("image_std", c.image_std);
  v.Field("image_bgr", c.image_bgr);
  v.Field("backbone_depth", c.backbone_depth);
  v.Field("backbone_out_stages", c.backbone_out_stages);
  v.Field("fpn_levels", c.fpn_levels);
  v.Field("embed_dims", c.embed_dims);
  v.Field("ffn_dims", c.ffn_dims);
  v.Field("bev_h", c.bev_h);
  v.Field("bev_w", c.bev_w);
  v.Field("pc_range", c.pc_range);
  v.Field("encoder_layers", c.encoder_layers);
  v.Field("pillar_points", c.pillar_points);
  v.Field("sca_heads", c.sca_heads);
  v.Field("sca_points", c.sca_points);
  v.Field("sca_query_pos", c.sca_query_pos);
  v.Field("dropout", c.dropout);
  v.Field("bev_frame", c.bev_frame);
  v.Field("lidar_to_ego_translation", c.lidar_to_ego_translation);
  v.Field("lidar_to_ego_rotation", c.lidar_to_ego_rotation);
  v.Field("can_bus_layout", c.can_bus_layout);
  v.TemporalFusion("temporal_fusion", c.temporal_fusion, c.temporal_module);
  v.Field("alignment", c.alignment);
  v.Field("rotate_center", c.rotate_center);
  v.Field("tsa_heads", c.tsa_heads);
  v.Field("tsa_points", c.tsa_points);
  v.Field("fusion", c.fusion);
  v.Field("fusion_window", c.fusion_window);
  v.Field("scan_directions", c.scan_directions);
  v.Field("temporal_mamba_dim", c.temporal_mamba_dim);
  v.Field("temporal_dropout", c.temporal_dropout);
  v.Nested("mamba", c.mamba);
  v.Field("decoder_layers", c.decoder_layers);
  v.Field("num_queries", c.num_queries);
  v.Field("num_classes", c.num_classes);
  v.Field("query_interaction", c.query_interaction);
  v.Field("decoder_heads", c.decoder_heads);
  v.Field("decoder_points", c.decoder_points);
  v.Field("max_detections", c.max_detections);
  v.Field("post_center_range", c.post_center_range);
  v.Field("code_size", c.code_size);
  v.Field("motion_head", c.motion_head);
  v.Field("planning_head", c.planning_head);
  v.Field("motion_modes", c.motion_modes);
  v.Field("future_steps", c.future_steps);
  v.Field("future_step_s", c.future_step_s);
}

// ---- Enum spellings ---------------------------------------------------------------------------

template <typename E>
using EnumNames = std::vector<std::pair<E, const char*>>;

const EnumNames<FusionBlock>& NamesOf(FusionBlock) {
  static const EnumNames<FusionBlock> kNames = {{FusionBlock::kConv, "conv"},
                                                {FusionBlock::kConcat, "concat"}};
  return kNames;
}

const EnumNames<PrevBevAlignment>& NamesOf(PrevBevAlignment) {
  static const EnumNames<PrevBevAlignment> kNames = {{PrevBevAlignment::kRigid, "rigid"},
                                                     {PrevBevAlignment::kBevFormer, "bevformer"}};
  return kNames;
}

const EnumNames<BevFrame>& NamesOf(BevFrame) {
  static const EnumNames<BevFrame> kNames = {{BevFrame::kEgo, "ego"}, {BevFrame::kLidar, "lidar"}};
  return kNames;
}

const EnumNames<CanBusLayout>& NamesOf(CanBusLayout) {
  static const EnumNames<CanBusLayout> kNames = {{CanBusLayout::kMambaBev, "mambabev"},
                                                 {CanBusLayout::kBevFormer, "bevformer"}};
  return kNames;
}

// temporal_fusion's spellings: off, or the module that fuses.
constexpr const char kNoTemporalFusion[] = "none";
const EnumNames<TemporalModule>& NamesOf(TemporalModule) {
  static const EnumNames<TemporalModule> kNames = {{TemporalModule::kMamba, "mamba"},
                                                   {TemporalModule::kSelfAttention, "tsa"}};
  return kNames;
}

const EnumNames<QueryInteraction>& NamesOf(QueryInteraction) {
  static const EnumNames<QueryInteraction> kNames = {
      {QueryInteraction::kMamba, "mamba"}, {QueryInteraction::kSelfAttention, "self_attention"}};
  return kNames;
}

const EnumNames<ScanPath>& NamesOf(ScanPath) {
  static const EnumNames<ScanPath> kNames = {{ScanPath::kSequential, "sequential"},
                                             {ScanPath::kChunked, "chunked"},
                                             {ScanPath::kFused, "fused"},
                                             {ScanPath::kAuto, "auto"}};
  return kNames;
}

// ---- Reading ----------------------------------------------------------------------------------

[[noreturn]] void FieldError(const std::string& path, const std::string& detail) {
  throw ConfigError(path + ": " + detail);
}

[[noreturn]] void WrongType(const std::string& path, const char* expected, const Json& v) {
  FieldError(path, std::string("expected ") + expected + ", got " + JsonTypeName(v));
}

int64_t ReadInt(const Json& v, const std::string& path) {
  if (!v.is_number_integer()) WrongType(path, "integer", v);
  // ParseStrictJson makes such a literal a double; a value built in code may still hold one.
  if (v.is_number_unsigned() &&
      v.get<uint64_t>() > static_cast<uint64_t>(std::numeric_limits<int64_t>::max()))
    FieldError(path, "expected an integer within int64 range, got " + v.dump());
  return v.get<int64_t>();
}

float ReadFloat(const Json& v, const std::string& path) {
  if (!v.is_number()) WrongType(path, "number", v);
  const double d = v.get<double>();
  if (std::fabs(d) > std::numeric_limits<float>::max())
    FieldError(path, "expected a number within float range, got " + v.dump());
  return static_cast<float>(d);
}

// Reads the members of one JSON object into a struct through VisitFields / VisitMambaFields.
class Reader {
 public:
  Reader(const Json& object, std::string prefix)
      : object_(object), prefix_(std::move(prefix)) {}

  void Field(const char* name, int64_t& out) {
    if (const Json* v = Get(name)) out = ReadInt(*v, Path(name));
  }
  void Field(const char* name, float& out) {
    if (const Json* v = Get(name)) out = ReadFloat(*v, Path(name));
  }
  void Field(const char* name, bool& out) {
    if (const Json* v = Get(name)) {
      if (!v->is_boolean()) WrongType(Path(name), "bool", *v);
      out = v->get<bool>();
    }
  }
  void Field(const char* name, std::string& out) {
    if (const Json* v = Get(name)) {
      if (!v->is_string()) WrongType(Path(name), "string", *v);
      out = v->get<std::string>();
    }
  }
  template <size_t N>
  void Field(const char* name, std::array<float, N>& out) {
    const Json* v = Get(name);
    if (!v) return;
    const std::string path = Path(name);
    const std::string expected = "array of " + std::to_string(N) + " numbers";
    if (!v->is_array()) WrongType(path, expected.c_str(), *v);
    if (v->size() != N)
      FieldError(path, "expected " + expected + ", got " + std::to_string(v->size()) + " elements");
    for (size_t i = 0; i < N; ++i) out[i] = ReadFloat((*v)[i], Element(path, i));
  }
  void Field(const char* name, std::vector<int64_t>& out) {
    const Json* v = Get(name);
    if (!v) return;
    const std::string path = Path(name);
    if (!v->is_array()) WrongType(path, "array of integers", *v);
    std::vector<int64_t> values;
    for (size_t i = 0; i < v->size(); ++i) values.push_back(ReadInt((*v)[i], Element(path, i)));
    out = std::move(values);
  }
  template <typename E, typename = std::enable_if_t<std::is_enum_v<E>>>
  void Field(const char* name, E& out) {
    const Json* v = Get(name);
    if (!v) return;
    std::string choices;
    for (const auto& [value, spelling] : NamesOf(E{})) {
      choices += (choices.empty() ? "" : ", ") + std::string(spelling);
      if (v->is_string() && v->get_ref<const std::string&>() == spelling) {
        out = value;
        return;
      }
    }
    const std::string got =
        v->is_string() ? "\"" + v->get<std::string>() + "\"" : JsonTypeName(*v);
    FieldError(Path(name), "expected one of {" + choices + "}, got " + got);
  }
  // "none" | "mamba" | "tsa"; true and false (files written before the choice of module) mean
  // "mamba" and "none". "none" leaves `module` as it was.
  void TemporalFusion(const char* name, bool& on, TemporalModule& module) {
    const Json* v = Get(name);
    if (!v) return;
    if (v->is_boolean()) {
      on = v->get<bool>();
      if (on) module = TemporalModule::kMamba;
      return;
    }
    if (v->is_string() && v->get_ref<const std::string&>() == kNoTemporalFusion) {
      on = false;
      return;
    }
    for (const auto& [value, spelling] : NamesOf(TemporalModule{})) {
      if (v->is_string() && v->get_ref<const std::string&>() == spelling) {
        on = true;
        module = value;
        return;
      }
    }
    const std::string got =
        v->is_string() ? "\"" + v->get<std::string>() + "\"" : JsonTypeName(*v);
    FieldError(Path(name), "expected one of {none, mamba, tsa} (or a bool), got " + got);
  }
  void Nested(const char* name, Mamba2Config& out) {
    const Json* v = Get(name);
    if (!v) return;
    if (!v->is_object()) WrongType(Path(name), "object", *v);
    Reader nested(*v, Path(name) + ".");
    VisitMambaFields(out, nested);
    nested.RefuseUnknown({});
  }

  // Throws for the first member that no Field()/Nested() call named and that is not in `extra`.
  void RefuseUnknown(const std::set<std::string>& extra) const {
    for (auto it = object_.begin(); it != object_.end(); ++it)
      if (!known_.count(it.key()) && !extra.count(it.key()))
        FieldError(prefix_ + it.key(), "unknown field");
  }

 private:
  const Json* Get(const char* name) {
    known_.insert(name);
    const auto it = object_.find(name);
    return it == object_.end() ? nullptr : &*it;
  }
  std::string Path(const char* name) const { return prefix_ + name; }
  static std::string Element(const std::string& path, size_t i) {
    return path + "[" + std::to_string(i) + "]";
  }

  const Json& object_;
  std::string prefix_;
  std::set<std::string> known_;
};

// ---- Writing ----------------------------------------------------------------------------------

// The double nearest to the shortest decimal that reads back as `f` (0.1f -> 0.1, not
// 0.100000001490116).
double ShortestDouble(float f) {
  char buf[32];
  const auto written = std::to_chars(buf, buf + sizeof(buf), f);
  double d = 0.0;
  std::from_chars(buf, written.ptr, d);
  return d;
}

class Writer {
 public:
  explicit Writer(std::string prefix = "") : prefix_(std::move(prefix)) {}

  void Field(const char* name, int64_t v) { out_[name] = v; }
  void Field(const char* name, float v) { out_[name] = Finite(name, v); }
  void Field(const char* name, bool v) { out_[name] = v; }
  void Field(const char* name, const std::string& v) { out_[name] = v; }
  template <size_t N>
  void Field(const char* name, const std::array<float, N>& v) {
    Json a = Json::array();
    for (float f : v) a.push_back(Finite(name, f));
    out_[name] = std::move(a);
  }
  void Field(const char* name, const std::vector<int64_t>& v) { out_[name] = Json(v); }
  template <typename E, typename = std::enable_if_t<std::is_enum_v<E>>>
  void Field(const char* name, E v) {
    for (const auto& [value, spelling] : NamesOf(E{}))
      if (value == v) out_[name] = spelling;
  }
  void TemporalFusion(const char* name, bool on, TemporalModule module) {
    if (!on) {
      out_[name] = kNoTemporalFusion;
      return;
    }
    Field(name, module);
  }
  void Nested(const char* name, const Mamba2Config& m) {
    Writer nested(prefix_ + name + ".");
    VisitMambaFields(m, nested);
    out_[name] = nested.Take();
  }

  Json Take() { return std::move(out_); }

 private:
  // JSON has no NaN or infinity (nlohmann would write null, which reads back as a type error).
  double Finite(const char* name, float v) const {
    if (!std::isfinite(v))
      FieldError(prefix_ + name, "cannot write a non-finite number (" + std::to_string(v) + ")");
    return ShortestDouble(v);
  }

  std::string prefix_;
  Json out_ = Json::object();
};

}  // namespace

ModelConfig ConfigFromJson(const Json& value) {
  if (!value.is_object()) WrongType("config", "object", value);
  ModelConfig config;
  if (const auto preset = value.find("preset"); preset != value.end()) {
    if (!preset->is_string()) WrongType("preset", "string", *preset);
    config = Preset(preset->get<std::string>());
  }
  Reader reader(value, "");
  VisitFields(config, reader);
  reader.RefuseUnknown({"preset"});
  config.Validate();
  return config;
}

ModelConfig ConfigFromFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw ConfigError(path + ": cannot open");
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  try {
    return ConfigFromJson(ParseStrictJson<Json>(text));
  } catch (const JsonParseError& e) {
    throw ConfigError(path + ": " + e.what());
  } catch (const ConfigError& e) {
    throw ConfigError(path + ": " + e.what());
  }
}

Json ConfigToJson(const ModelConfig& config) {
  Writer writer;
  VisitFields(config, writer);
  return writer.Take();
}

}  // namespace mambabev
