#include "model/backbone/resnet.h"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <utility>
#include <variant>

namespace mambabev {

// Conv options hold c10::variant in LibTorch 1.x and std::variant in 2.x: the unqualified call
// below finds the matching get by argument-dependent lookup.
using std::get;

namespace {

constexpr int64_t kStemChannels = 64;
constexpr int64_t kBottleneckExpansion = 4;

bool IsBottleneck(int64_t depth) { return depth >= 50; }

// Blocks per stage (layer1..layer4).
std::vector<int64_t> BlocksPerStage(int64_t depth) {
  switch (depth) {
    case 18: return {2, 2, 2, 2};
    case 34: return {3, 4, 6, 3};
    case 50: return {3, 4, 6, 3};
    case 101: return {3, 4, 23, 3};
    default:
      throw ConfigError("backbone_depth must be one of {18, 34, 50, 101}; was " +
                        std::to_string(depth));
  }
}

void ValidateStages(const std::vector<int64_t>& stages) {
  if (stages.empty()) throw ConfigError("backbone_out_stages must not be empty; was []");
  for (size_t i = 0; i < stages.size(); ++i) {
    if (stages[i] < 1 || stages[i] > 4) {
      throw ConfigError("backbone_out_stages entries must be in 1..4; was " +
                        std::to_string(stages[i]));
    }
    if (i > 0 && stages[i] <= stages[i - 1]) {
      throw ConfigError("backbone_out_stages must be strictly increasing; was " +
                        std::to_string(stages[i]));
    }
  }
}

torch::nn::Conv2d MakeConv(int64_t in, int64_t out, int64_t kernel, int64_t stride) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, kernel)
                               .stride(stride)
                               .padding(kernel / 2)
                               .bias(false));
}

// Output size of a conv along one axis.
int64_t ConvOut(int64_t in, const torch::nn::detail::ConvNdOptions<2>& o, int axis) {
  const int64_t k = (*o.kernel_size())[axis];
  const int64_t p = (*get<torch::ExpandingArray<2>>(o.padding()))[axis];
  return (in + 2 * p - (*o.dilation())[axis] * (k - 1) - 1) / (*o.stride())[axis] + 1;
}

// 2 * MACs of `conv` on height x width; updates both to the output size.
double ConvFlopsOf(const torch::nn::Conv2d& conv, int64_t* height, int64_t* width) {
  const auto& o = conv->options;
  *height = ConvOut(*height, o, 0);
  *width = ConvOut(*width, o, 1);
  const double macs_per_pixel = static_cast<double>(o.in_channels() / o.groups()) *
                                o.out_channels() * (*o.kernel_size())[0] * (*o.kernel_size())[1];
  return 2.0 * macs_per_pixel * static_cast<double>(*height) * static_cast<double>(*width);
}

torch::Tensor MaxPool(const torch::Tensor& x) { return torch::max_pool2d(x, 3, 2, 1); }

}  // namespace

int64_t ResNetStageChannels(int64_t depth, int64_t stage) {
  BlocksPerStage(depth);  // validates depth
  if (stage < 1 || stage > 4) {
    throw ConfigError("backbone_out_stages entries must be in 1..4; was " + std::to_string(stage));
  }
  const int64_t base = IsBottleneck(depth) ? kStemChannels * kBottleneckExpansion : kStemChannels;
  return base << (stage - 1);
}

// ---- ResidualBlock ---------------------------------------------------------------------------

ResidualBlockImpl::ResidualBlockImpl(int64_t in_channels, int64_t planes, int64_t stride,
                                     bool bottleneck) {
  if (bottleneck) {
    convs_ = {MakeConv(in_channels, planes, 1, 1), MakeConv(planes, planes, 3, stride),
              MakeConv(planes, planes * kBottleneckExpansion, 1, 1)};
  } else {
    convs_ = {MakeConv(in_channels, planes, 3, stride), MakeConv(planes, planes, 3, 1)};
  }
  for (size_t i = 0; i < convs_.size(); ++i) {
    const std::string n = std::to_string(i + 1);
    register_module("conv" + n, convs_[i]);
    norms_.push_back(register_module(
        "bn" + n, torch::nn::BatchNorm2d(convs_[i]->options.out_channels())));
  }
  const int64_t out = out_channels();
  if (stride != 1 || in_channels != out) {
    down_conv_ = MakeConv(in_channels, out, 1, stride);
    down_norm_ = torch::nn::BatchNorm2d(out);
    downsample_ = register_module("downsample", torch::nn::Sequential(down_conv_, down_norm_));
  }
}

int64_t ResidualBlockImpl::out_channels() const { return convs_.back()->options.out_channels(); }

torch::Tensor ResidualBlockImpl::forward(const torch::Tensor& x) {
  torch::Tensor y = x;
  for (size_t i = 0; i < convs_.size(); ++i) {
    y = norms_[i]->forward(convs_[i]->forward(y));
    if (i + 1 < convs_.size()) y = torch::relu(y);
  }
  const torch::Tensor identity = downsample_ ? downsample_->forward(x) : x;
  return torch::relu(y + identity);
}

torch::Tensor ResidualBlockImpl::ForwardFolded(const torch::Tensor& x) const {
  if (folded_.empty()) throw std::logic_error("ResidualBlock: ForwardFolded() before Fold()");
  torch::Tensor y = x;
  for (size_t i = 0; i < convs_.size(); ++i) {
    y = folded_[i](y);
    if (i + 1 < convs_.size()) y.relu_();
  }
  y += downsample_ ? folded_.back()(x) : x;
  return y.relu_();
}

void ResidualBlockImpl::Fold(ConvLayout layout) {
  std::vector<FoldedConv> folded;
  for (size_t i = 0; i < convs_.size(); ++i) {
    folded.push_back(FoldConvBatchNorm(*convs_[i], *norms_[i], layout));
  }
  if (downsample_) {
    folded.push_back(FoldConvBatchNorm(*down_conv_, *down_norm_, layout));
  }
  folded_ = std::move(folded);
}

void ResidualBlockImpl::ClearFolded() { folded_.clear(); }

double ResidualBlockImpl::ConvFlops(int64_t* height, int64_t* width) const {
  const int64_t in_height = *height, in_width = *width;
  double flops = 0.0;
  for (const auto& conv : convs_) flops += ConvFlopsOf(conv, height, width);
  if (downsample_) {
    int64_t h = in_height, w = in_width;
    flops += ConvFlopsOf(down_conv_, &h, &w);
  }
  return flops;
}

// ---- ResNet ----------------------------------------------------------------------------------

ResNetImpl::ResNetImpl(int64_t depth, std::vector<int64_t> out_stages)
    : depth_(depth), out_stages_(std::move(out_stages)) {
  const std::vector<int64_t> blocks = BlocksPerStage(depth_);
  ValidateStages(out_stages_);
  conv1 = register_module("conv1", torch::nn::Conv2d(torch::nn::Conv2dOptions(3, kStemChannels, 7)
                                                         .stride(2)
                                                         .padding(3)
                                                         .bias(false)));
  bn1 = register_module("bn1", torch::nn::BatchNorm2d(kStemChannels));
  int64_t in_channels = kStemChannels;
  std::vector<torch::nn::Sequential> layers;
  for (int64_t stage = 0; stage < out_stages_.back(); ++stage) {
    torch::nn::Sequential layer;
    const int64_t planes = kStemChannels << stage;
    for (int64_t b = 0; b < blocks[stage]; ++b) {
      const int64_t stride = (stage > 0 && b == 0) ? 2 : 1;
      ResidualBlock block(in_channels, planes, stride, IsBottleneck(depth_));
      in_channels = block->out_channels();
      layer->push_back(block);
    }
    layers.push_back(register_module("layer" + std::to_string(stage + 1), layer));
  }
  layers.resize(4, torch::nn::Sequential(nullptr));
  layer1 = layers[0];
  layer2 = layers[1];
  layer3 = layers[2];
  layer4 = layers[3];

  torch::NoGradGuard no_grad;
  for (auto& module : modules(/*include_self=*/false)) {
    if (auto* conv = module->as<torch::nn::Conv2dImpl>()) {
      torch::nn::init::kaiming_normal_(conv->weight, 0.0, torch::kFanOut, torch::kReLU);
    } else if (auto* bn = module->as<torch::nn::BatchNorm2dImpl>()) {
      bn->weight.fill_(1.0);
      bn->bias.zero_();
    }
  }
}

ResNetImpl::ResNetImpl(const ModelConfig& config)
    : ResNetImpl(config.backbone_depth, config.backbone_out_stages) {}

std::vector<int64_t> ResNetImpl::out_channels() const {
  std::vector<int64_t> channels;
  for (int64_t s : out_stages_) channels.push_back(ResNetStageChannels(depth_, s));
  return channels;
}

std::vector<torch::Tensor> ResNetImpl::forward(const torch::Tensor& x) {
  if (!is_training() && !torch::GradMode::is_enabled() && inference_ready()) {
    if (WeightsFingerprint() != cache_fingerprint_) {
      throw std::logic_error(
          "ResNet: weights changed since PrepareForInference(); call it again (or "
          "ClearInferenceCache())");
    }
    return ForwardFolded(x);
  }
  std::vector<torch::Tensor> outputs;
  torch::Tensor y = MaxPool(torch::relu(bn1->forward(conv1->forward(x))));
  std::vector<torch::nn::Sequential> layers = Layers();
  for (int64_t stage = 1; stage <= out_stages_.back(); ++stage) {
    y = layers[stage - 1]->forward(y);
    if (std::count(out_stages_.begin(), out_stages_.end(), stage)) outputs.push_back(y);
  }
  return outputs;
}

std::vector<torch::Tensor> ResNetImpl::ForwardFolded(const torch::Tensor& x) const {
  std::vector<torch::Tensor> outputs;
  torch::Tensor y = MaxPool(stem_folded_(x).relu_());
  const std::vector<torch::nn::Sequential> layers = Layers();
  for (int64_t stage = 1; stage <= out_stages_.back(); ++stage) {
    torch::nn::Sequential layer = layers[stage - 1];
    for (size_t b = 0; b < layer->size(); ++b) y = layer->ptr<ResidualBlockImpl>(b)->ForwardFolded(y);
    if (std::count(out_stages_.begin(), out_stages_.end(), stage)) {
      outputs.push_back(y.is_mkldnn() ? y.to_dense() : y.contiguous());
    }
  }
  return outputs;
}

void ResNetImpl::PrepareForInference() {
  // MKL-DNN convolutions take float32 only; reduced precision runs channels-last.
  const torch::Tensor& weight = conv1->weight;
  PrepareForInference(weight.scalar_type() == torch::kFloat ? FastestConvLayout(weight.device())
                                                            : ConvLayout::kChannelsLast);
}

void ResNetImpl::PrepareForInference(ConvLayout layout) {
  ClearInferenceCache();
  stem_folded_ = FoldConvBatchNorm(*conv1, *bn1, layout);
  for (torch::nn::Sequential layer : Layers()) {
    for (size_t b = 0; b < layer->size(); ++b) layer->ptr<ResidualBlockImpl>(b)->Fold(layout);
  }
  cache_fingerprint_ = WeightsFingerprint();
}

void ResNetImpl::ClearInferenceCache() {
  cache_fingerprint_.clear();
  stem_folded_ = FoldedConv();
  for (torch::nn::Sequential layer : Layers()) {
    for (size_t b = 0; b < layer->size(); ++b) layer->ptr<ResidualBlockImpl>(b)->ClearFolded();
  }
}

std::vector<torch::nn::Sequential> ResNetImpl::Layers() const {
  const std::vector<torch::nn::Sequential> all = {layer1, layer2, layer3, layer4};
  return {all.begin(), all.begin() + out_stages_.back()};
}

std::vector<int64_t> ResNetImpl::WeightsFingerprint() const {
  std::vector<int64_t> fingerprint;
  auto add = [&fingerprint](const torch::Tensor& t) {
    fingerprint.push_back(reinterpret_cast<int64_t>(t.data_ptr()));
    // Inference tensors (made under c10::InferenceMode) have no version counter.
    fingerprint.push_back(t.is_inference() ? -1 : static_cast<int64_t>(t._version()));
  };
  for (const auto& p : parameters()) add(p);
  for (const auto& b : buffers()) add(b);
  return fingerprint;
}

double ResNetImpl::ConvFlops(int64_t height, int64_t width) const {
  double flops = ConvFlopsOf(conv1, &height, &width);
  height = (height - 1) / 2 + 1;  // max pool 3x3, stride 2, padding 1
  width = (width - 1) / 2 + 1;
  const std::vector<torch::nn::Sequential> layers = Layers();
  for (int64_t stage = 1; stage <= out_stages_.back(); ++stage) {
    torch::nn::Sequential layer = layers[stage - 1];
    for (size_t b = 0; b < layer->size(); ++b) {
      flops += layer->ptr<ResidualBlockImpl>(b)->ConvFlops(&height, &width);
    }
  }
  return flops;
}

}  // namespace mambabev
