// End to end: a MambaBEV model's shared parts written as a BEVFormer checkpoint (by a Python
// fixture, with BEVFormer's own extra keys), converted by convert_bevformer.py, and loaded into
// a fresh model: every shared tensor arrives intact, only MambaBEV's own parts are missing.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "model/core/config_json.h"
#include "model/core/weights.h"
#include "model/mambabev.h"

namespace mambabev {
namespace {

namespace fs = std::filesystem;

void RunCommand(const std::string& command) {
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
}

void ConvertAndLoad(const ModelConfig& config, const std::string& flags) {
  const fs::path dir = fs::temp_directory_path() / ("mambabev_convert_" + config.name + flags.substr(0, 3));
  fs::create_directories(dir);
  torch::manual_seed(1);
  MambaBEV source(config);
  SaveModule(*source, (dir / "source.safetensors").string(), {});
  const std::string py = MAMBABEV_TORCH_PYTHON;
  const std::string tools = MAMBABEV_CONVERT_DIR;
  RunCommand(py + " " + tools + "/make_bevformer_checkpoint.py " + (dir / "source.safetensors").string() +
      " " + (dir / "bevformer.pth").string());
  RunCommand(py + " " + tools + "/convert_bevformer.py " + (dir / "bevformer.pth").string() + " " +
      (dir / "converted.safetensors").string() + " " + flags + " > " + (dir / "summary.json").string());

  torch::manual_seed(2);
  MambaBEV target(config);
  LoadOptions options;
  options.allow_partial = true;
  const LoadReport report = LoadModule(*target, (dir / "converted.safetensors").string(), options);
  EXPECT_TRUE(report.unexpected.empty()) << report.ToString();
  EXPECT_TRUE(report.shape_mismatches.empty()) << report.ToString();
  EXPECT_TRUE(report.dtype_mismatches.empty()) << report.ToString();
  ASSERT_FALSE(report.missing.empty());
  for (const std::string& name : report.missing) {
    const bool mamba_part = name.find("attentions.0.") != std::string::npos &&
                            (name.find(".encoder.") != std::string::npos ||
                             name.find(".mamba.") != std::string::npos);
    EXPECT_TRUE(mamba_part) << "missing a shared tensor: " << name;
  }
  const auto src = source->named_parameters();
  size_t compared = 0;
  for (const auto& p : target->named_parameters()) {
    const bool missing = std::find(report.missing.begin(), report.missing.end(), p.key()) != report.missing.end();
    if (missing) continue;
    EXPECT_TRUE(torch::equal(p.value(), src[p.key()])) << p.key();
    ++compared;
  }
  EXPECT_GT(compared, 100u);
  fs::remove_all(dir);
}

TEST(ConvertIntoModel, SharedPartsOfABevFormerCheckpointLoadIntoMambaBEV) {
  ConvertAndLoad(Preset("small"), "");
}

TEST(ConvertIntoModel, SelfAttentionAblationKeepsTheDecoderSelfAttention) {
  ModelConfig config = Preset("small");
  config.query_interaction = QueryInteraction::kSelfAttention;
  config.name = "small_sa";
  ConvertAndLoad(config, "--keep-self-attention");
}

// The keys and shapes the converter requires of a bevformer-* checkpoint are exactly the C++
// network's tensors (without BatchNorm's step counters, which it drops).
TEST(ConvertIntoModel, ConverterKeysAreTheBevFormerPresetsTensors) {
  for (const std::string preset : {"bevformer-tiny", "bevformer-small", "bevformer-base"}) {
    SCOPED_TRACE(preset);
    const fs::path json = fs::temp_directory_path() / ("mambabev_keys_" + preset + ".json");
    RunCommand(std::string(MAMBABEV_TORCH_PYTHON) + " " + MAMBABEV_CONVERT_DIR +
        "/convert_bevformer.py --expected-keys " + preset + " > " + json.string());
    std::ifstream in(json);
    const nlohmann::json expected = nlohmann::json::parse(in);
    fs::remove(json);
    std::map<std::string, std::vector<int64_t>> ours;
    {
      MambaBEV model(Preset(preset));
      for (const auto& [name, tensor] : NamedTensors(*model))
        if (name.find("num_batches_tracked") == std::string::npos) ours[name] = tensor.sizes().vec();
    }
    std::map<std::string, std::vector<int64_t>> theirs;
    for (const auto& [name, shape] : expected.items()) theirs[name] = shape.get<std::vector<int64_t>>();
    EXPECT_EQ(ours.size(), theirs.size());
    for (const auto& [name, shape] : ours) {
      const auto it = theirs.find(name);
      if (it == theirs.end()) {
        ADD_FAILURE() << "the converter does not expect " << name;
      } else {
        EXPECT_EQ(shape, it->second) << name;
      }
    }
    for (const auto& [name, shape] : theirs) EXPECT_TRUE(ours.count(name)) << "no such tensor: " << name;
  }
}

// A whole bevformer-tiny checkpoint (BEVFormer's keys, level_embeds' four rows, counters,
// code_weights) converted with --preset becomes a model directory that loads strictly.
TEST(ConvertIntoModel, WholeBevFormerCheckpointServesAsAModelDirectory) {
  const fs::path dir = fs::temp_directory_path() / "mambabev_convert_bevformer_tiny";
  fs::remove_all(dir);
  fs::create_directories(dir);
  torch::manual_seed(5);
  MambaBEV source(Preset("bevformer-tiny"));
  SaveModule(*source, (dir / "source.safetensors").string(), {});
  const std::string py = MAMBABEV_TORCH_PYTHON;
  const std::string tools = MAMBABEV_CONVERT_DIR;
  RunCommand(py + " " + tools + "/make_bevformer_checkpoint.py " + (dir / "source.safetensors").string() +
      " " + (dir / "bevformer.pth").string() + " --whole");
  RunCommand(py + " " + tools + "/convert_bevformer.py " + (dir / "bevformer.pth").string() + " " +
      (dir / "model").string() + " --preset bevformer-tiny > " + (dir / "summary.json").string());

  const ModelConfig config = ConfigFromFile((dir / "model" / "config.json").string());
  EXPECT_EQ(config.name, "bevformer-tiny");
  torch::manual_seed(6);
  MambaBEV target(config);
  const LoadReport report = LoadModule(*target, (dir / "model" / "model.safetensors").string());
  ASSERT_TRUE(report.ok()) << report.ToString();
  EXPECT_TRUE(report.absent_optional.size() > 0);  // the counters the converter drops
  const auto src = source->named_parameters();
  for (const auto& p : target->named_parameters()) EXPECT_TRUE(torch::equal(p.value(), src[p.key()])) << p.key();
  fs::remove_all(dir);
}

}  // namespace
}  // namespace mambabev
