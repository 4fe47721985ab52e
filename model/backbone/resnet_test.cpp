#include "model/backbone/resnet.h"

#include <gtest/gtest.h>
#include <torch/script.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <string>

#include "model/core/weights.h"

namespace mambabev {
namespace {

using TensorMap = std::map<std::string, torch::Tensor>;

// Reference data written by torchvision_fixture.py (next to this file) into the working directory
// (the build tree under CTest). Generated once per test process.
struct TorchvisionFixture {
  std::string dir;
  std::string error;  // empty when the script succeeded
};

const TorchvisionFixture& GetTorchvisionFixture() {
  static const TorchvisionFixture fixture = [] {
    TorchvisionFixture f;
    const auto script = std::filesystem::path(__FILE__).parent_path() / "torchvision_fixture.py";
    f.dir = (std::filesystem::current_path() / "torchvision_fixture").string();
    const std::string command =
        "/usr/bin/python3 '" + script.string() + "' '" + f.dir + "' 2>&1";
    std::string output;
    FILE* pipe = popen(command.c_str(), "r");
    if (pipe == nullptr) {
      f.error = "cannot run: " + command;
      return f;
    }
    char buffer[512];
    while (fgets(buffer, sizeof(buffer), pipe) != nullptr) output += buffer;
    const int status = pclose(pipe);
    if (status != 0) {
      f.error = "the torchvision fixture failed (status " + std::to_string(status) +
                "); torchvision for /usr/bin/python3 is required.\ncommand: " + command +
                "\noutput:\n" + output;
    }
    return f;
  }();
  return fixture;
}

struct Reference {
  TensorMap state;    // torchvision state_dict without fc.*
  TensorMap outputs;  // "input", "layer1".."layer4"
};

TensorMap ToMap(const c10::IValue& dict) {
  TensorMap map;
  for (const auto& entry : dict.toGenericDict()) {
    map[entry.key().toStringRef()] = entry.value().toTensor();
  }
  return map;
}

Reference LoadReference(const std::string& name) {
  const torch::jit::Module holder =
      torch::jit::load(GetTorchvisionFixture().dir + "/" + name + ".pt");
  return {ToMap(holder.attr("state")), ToMap(holder.attr("outputs"))};
}

// Max |actual - expected| relative to max(1, max |expected|).
double ScaledMaxError(const torch::Tensor& actual, const torch::Tensor& expected) {
  const double scale = std::max(1.0, expected.abs().max().item<double>());
  return (actual - expected).abs().max().item<double>() / scale;
}

// Measured: ~1.5e-6 for every path (fp32 rounding through 16 or 8 blocks).
constexpr double kTolerance = 2e-5;

void ExpectStagesMatch(const std::vector<torch::Tensor>& outputs, const TensorMap& reference,
                       const std::string& path) {
  ASSERT_EQ(outputs.size(), 4u) << path;
  for (int s = 0; s < 4; ++s) {
    const std::string layer = "layer" + std::to_string(s + 1);
    const torch::Tensor& expected = reference.at(layer);
    ASSERT_EQ(outputs[s].sizes(), expected.sizes()) << path << " " << layer;
    EXPECT_TRUE(outputs[s].is_contiguous()) << path << " " << layer;
    EXPECT_LT(ScaledMaxError(outputs[s], expected), kTolerance) << path << " " << layer;
  }
}

void CheckAgainstTorchvision(int64_t depth, const std::string& name) {
  const TorchvisionFixture& fixture = GetTorchvisionFixture();
  ASSERT_TRUE(fixture.error.empty()) << fixture.error;
  const Reference reference = LoadReference(name);
  ResNet net(depth, std::vector<int64_t>{1, 2, 3, 4});
  LoadOptions strict;
  strict.optional_names = {};  // every torchvision key, num_batches_tracked included
  const LoadReport report = LoadModule(*net, reference.state, strict, name);
  ASSERT_TRUE(report.ok()) << report.ToString();
  EXPECT_EQ(report.loaded.size(), reference.state.size());
  net->eval();
  torch::NoGradGuard no_grad;
  const torch::Tensor& input = reference.outputs.at("input");
  ExpectStagesMatch(net->forward(input), reference.outputs, "eval");
  net->PrepareForInference(ConvLayout::kContiguous);
  ExpectStagesMatch(net->forward(input), reference.outputs, "folded");
  net->PrepareForInference(ConvLayout::kChannelsLast);
  ExpectStagesMatch(net->forward(input), reference.outputs, "folded channels_last");
  net->PrepareForInference(ConvLayout::kMkldnn);
  ExpectStagesMatch(net->forward(input), reference.outputs, "folded mkldnn");
  net->PrepareForInference();  // the default layout
  {
    c10::InferenceMode inference;
    ExpectStagesMatch(net->forward(input), reference.outputs, "folded under InferenceMode");
  }
}

TEST(ResNetTorchvisionTest, ResNet18MatchesTorchvisionEvalAndFolded) {
  CheckAgainstTorchvision(18, "resnet18");
}

TEST(ResNetTorchvisionTest, ResNet50MatchesTorchvisionEvalAndFolded) {
  CheckAgainstTorchvision(50, "resnet50");
}

int64_t ParameterCount(const torch::nn::Module& module) {
  int64_t count = 0;
  for (const auto& p : module.parameters()) count += p.numel();
  return count;
}

TEST(ResNetTest, ParameterCountsMatchTorchvisionWithoutFc) {
  EXPECT_EQ(ParameterCount(*ResNet(18, std::vector<int64_t>{4})), 11176512);
  EXPECT_EQ(ParameterCount(*ResNet(50, std::vector<int64_t>{4})), 23508032);
  EXPECT_EQ(ParameterCount(*ResNet(101, std::vector<int64_t>{4})), 42500160);
}

TEST(ResNetTest, TorchvisionNamesForBottleneckAndDownsample) {
  ResNet net(50, std::vector<int64_t>{4});
  const auto params = net->named_parameters();
  const auto buffers = net->named_buffers();
  for (const char* name : {"conv1.weight", "bn1.bias", "layer1.0.conv3.weight",
                           "layer1.0.downsample.0.weight", "layer1.0.downsample.1.weight",
                           "layer4.2.bn3.weight"}) {
    EXPECT_NE(params.find(name), nullptr) << name;
  }
  EXPECT_NE(buffers.find("layer3.5.bn2.running_var"), nullptr);
  EXPECT_NE(buffers.find("layer2.0.downsample.1.num_batches_tracked"), nullptr);
  EXPECT_EQ(params.find("layer1.1.downsample.0.weight"), nullptr);
  EXPECT_EQ(params.find("fc.weight"), nullptr);
}

TEST(ResNetTest, StageShapesAndChannels) {
  ResNet net(18, std::vector<int64_t>{1, 2, 3, 4});
  EXPECT_EQ(net->out_channels(), (std::vector<int64_t>{64, 128, 256, 512}));
  EXPECT_EQ(ResNetStageChannels(101, 2), 512);
  EXPECT_EQ(ResNetStageChannels(34, 4), 512);
  EXPECT_EQ(ResNetStageChannels(50, 1), 256);
  net->eval();
  torch::NoGradGuard no_grad;
  const auto outputs = net->forward(torch::randn({2, 3, 64, 96}));
  ASSERT_EQ(outputs.size(), 4u);
  EXPECT_EQ(outputs[0].sizes(), (std::vector<int64_t>{2, 64, 16, 24}));
  EXPECT_EQ(outputs[1].sizes(), (std::vector<int64_t>{2, 128, 8, 12}));
  EXPECT_EQ(outputs[2].sizes(), (std::vector<int64_t>{2, 256, 4, 6}));
  EXPECT_EQ(outputs[3].sizes(), (std::vector<int64_t>{2, 512, 2, 3}));
  // Odd sizes round up at every stride-2 step: 65 -> 33 -> 17 -> 9 -> 5 -> 3.
  const auto odd = ResNet(18, std::vector<int64_t>{4})->forward(torch::randn({1, 3, 65, 97}));
  EXPECT_EQ(odd[0].sizes(), (std::vector<int64_t>{1, 512, 3, 4}));
}

TEST(ResNetTest, ConvFlopsMatchTorchvisionConvShapes) {
  // Sums of 2 * C_in * C_out * k * k * H_out * W_out over torchvision's convs (forward hooks).
  ResNet resnet50(50, std::vector<int64_t>{4});
  EXPECT_DOUBLE_EQ(resnet50->ConvFlops(224, 224), 8174272512.0);
  EXPECT_DOUBLE_EQ(resnet50->ConvFlops(480, 800), 62558208000.0);
  EXPECT_DOUBLE_EQ(ResNet(18, std::vector<int64_t>{4})->ConvFlops(224, 224), 3627122688.0);
  // Stopping at layer1 leaves out layer2..4.
  EXPECT_LT(ResNet(18, std::vector<int64_t>{1})->ConvFlops(224, 224), 3627122688.0 / 3);
}

TEST(ResNetTest, TrainingModeBackpropagatesAndUpdatesRunningStats) {
  torch::manual_seed(3);
  ResNet net(18, std::vector<int64_t>{3, 4});
  net->PrepareForInference(ConvLayout::kContiguous);  // must not affect training
  net->train();
  const auto outputs = net->forward(torch::randn({2, 3, 32, 32}));
  (outputs[0].sum() + outputs[1].sum()).backward();
  ASSERT_TRUE(net->conv1->weight.grad().defined());
  EXPECT_GT(net->conv1->weight.grad().abs().sum().item<double>(), 0.0);
  EXPECT_EQ(net->bn1->num_batches_tracked.item<int64_t>(), 1);
  EXPECT_GT(net->bn1->running_mean.abs().sum().item<double>(), 0.0);
}

TEST(ResNetTest, StaleInferenceCacheIsRefusedUntilPreparedAgain) {
  ResNet net(18, std::vector<int64_t>{4});
  net->eval();
  net->PrepareForInference(ConvLayout::kContiguous);
  ASSERT_TRUE(net->inference_ready());
  const torch::Tensor x = torch::randn({1, 3, 32, 32});
  {
    torch::NoGradGuard no_grad;
    net->layer2->ptr<ResidualBlockImpl>(0)->named_parameters()["conv1.weight"].mul_(0.5);
    try {
      net->forward(x);
      FAIL() << "expected std::logic_error";
    } catch (const std::logic_error& e) {
      EXPECT_NE(std::string(e.what()).find("PrepareForInference"), std::string::npos) << e.what();
    }
    net->PrepareForInference(ConvLayout::kContiguous);
    const torch::Tensor folded = net->forward(x)[0];
    net->ClearInferenceCache();
    EXPECT_FALSE(net->inference_ready());
    EXPECT_LT(ScaledMaxError(folded, net->forward(x)[0]), kTolerance);
  }
  // With grad mode on, eval uses the unfolded modules, so gradients reach the parameters.
  net->PrepareForInference(ConvLayout::kContiguous);
  net->forward(x)[0].sum().backward();
  EXPECT_TRUE(net->conv1->weight.grad().defined());
}

TEST(ResNetTest, InvalidDepthOrStagesNameTheField) {
  try {
    ResNet(20, std::vector<int64_t>{4});
    FAIL() << "expected ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_STREQ(e.what(), "backbone_depth must be one of {18, 34, 50, 101}; was 20");
  }
  try {
    ResNet(50, std::vector<int64_t>{3, 2});
    FAIL() << "expected ConfigError";
  } catch (const ConfigError& e) {
    EXPECT_STREQ(e.what(), "backbone_out_stages must be strictly increasing; was 2");
  }
  EXPECT_THROW(ResNet(50, std::vector<int64_t>{5}), ConfigError);
  EXPECT_THROW(ResNet(50, std::vector<int64_t>{}), ConfigError);
}

TEST(ResNetTest, BuildsFromPresets) {
  const ModelConfig tiny = Preset("tiny");
  ResNet net(tiny);
  EXPECT_EQ(net->depth(), 50);
  EXPECT_EQ(net->out_channels(), (std::vector<int64_t>{2048}));
  EXPECT_EQ(ResNet(Preset("small"))->out_channels(), (std::vector<int64_t>{256}));
}

TEST(ResNetTest, BuildsOnlyTheStagesUpToTheLastOutStage) {
  ResNet net(18, std::vector<int64_t>{2, 3});
  EXPECT_TRUE(net->layer3);
  EXPECT_FALSE(net->layer4);
  for (const auto& item : net->named_parameters()) {
    EXPECT_NE(item.key().rfind("layer4.", 0), 0u) << item.key();
  }
  // torchvision resnet18 without fc: 11,176,512 parameters; layer4 holds 8,393,728 of them.
  int64_t count = 0;
  for (const auto& p : net->parameters()) count += p.numel();
  EXPECT_EQ(count, 11176512 - 8393728);
  EXPECT_EQ(ResNet(18, std::vector<int64_t>{4})->parameters().size(), 60u);
  torch::NoGradGuard no_grad;
  net->eval();
  const std::vector<torch::Tensor> out = net->forward(torch::randn({1, 3, 64, 96}));
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[1].sizes(), (std::vector<int64_t>{1, 256, 4, 6}));
  EXPECT_GT(net->ConvFlops(64, 96), 0.0);
  net->PrepareForInference();
  EXPECT_EQ(net->forward(torch::randn({1, 3, 64, 96})).size(), 2u);
}

TEST(ResNetTest, InitialisationFollowsTorchvisionAndTheSeed) {
  torch::manual_seed(7);
  ResNet a(18, std::vector<int64_t>{4});
  torch::manual_seed(7);
  ResNet b(18, std::vector<int64_t>{4});
  EXPECT_TRUE(torch::equal(a->layer3->named_parameters()["1.conv2.weight"],
                           b->layer3->named_parameters()["1.conv2.weight"]));
  // kaiming normal, fan_out, ReLU gain: std = sqrt(2 / (C_out * k * k)).
  const torch::Tensor w = a->layer4->named_parameters()["0.conv1.weight"];  // [512, 256, 3, 3]
  EXPECT_NEAR(w.std().item<double>(), std::sqrt(2.0 / (512 * 9)), 0.002);
  EXPECT_TRUE(torch::equal(a->bn1->weight, torch::ones({64})));
  EXPECT_TRUE(torch::equal(a->bn1->bias, torch::zeros({64})));
}

}  // namespace
}  // namespace mambabev
