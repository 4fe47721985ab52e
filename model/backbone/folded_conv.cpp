#include "model/backbone/folded_conv.h"

#include <stdexcept>
#include <string>
#include <variant>

namespace mambabev {

// Conv options hold c10::variant in LibTorch 1.x and std::variant in 2.x: the unqualified calls
// below find the matching get / holds_alternative by argument-dependent lookup.
using std::get;
using std::holds_alternative;

namespace {

std::vector<int64_t> ToVector(const torch::ExpandingArray<2>& a) { return {(*a)[0], (*a)[1]}; }

torch::MemoryFormat FormatOf(ConvLayout layout) {
  return layout == ConvLayout::kChannelsLast ? torch::MemoryFormat::ChannelsLast
                                             : torch::MemoryFormat::Contiguous;
}

}  // namespace

ConvLayout FastestConvLayout(const torch::Device& device) {
  return device.is_cpu() && at::hasMKLDNN() ? ConvLayout::kMkldnn : ConvLayout::kChannelsLast;
}

torch::Tensor FoldedConv::operator()(const torch::Tensor& x) const {
  if (layout == ConvLayout::kMkldnn) {
    return torch::mkldnn_convolution(x.is_mkldnn() ? x : x.to_mkldnn(), weight, bias, padding,
                                     stride, dilation, groups);
  }
  const torch::Tensor input = x.is_mkldnn() ? x.to_dense() : x;
  return torch::conv2d(input.contiguous(FormatOf(layout)), weight, bias, stride, padding, dilation,
                       groups);
}

FoldedConv FoldConvBatchNorm(const torch::nn::Conv2dImpl& conv, const torch::nn::BatchNorm2dImpl& bn,
                             ConvLayout layout) {
  const auto& conv_options = conv.options;
  if (!holds_alternative<torch::ExpandingArray<2>>(conv_options.padding()) ||
      !holds_alternative<torch::enumtype::kZeros>(conv_options.padding_mode())) {
    throw std::invalid_argument("FoldConvBatchNorm: conv padding must be explicit zero padding");
  }
  if (!bn.options.affine() || !bn.options.track_running_stats()) {
    throw std::invalid_argument("FoldConvBatchNorm: bn must be affine with running statistics");
  }
  if (bn.options.num_features() != conv_options.out_channels()) {
    throw std::invalid_argument("FoldConvBatchNorm: bn.num_features (" +
                                std::to_string(bn.options.num_features()) +
                                ") must equal conv.out_channels (" +
                                std::to_string(conv_options.out_channels()) + ")");
  }
  if (layout == ConvLayout::kMkldnn &&
      (!conv.weight.device().is_cpu() || conv.weight.scalar_type() != torch::kFloat)) {
    throw std::invalid_argument("FoldConvBatchNorm: ConvLayout::kMkldnn needs a CPU float32 conv");
  }
  torch::NoGradGuard no_grad;
  const torch::Tensor scale = bn.weight / torch::sqrt(bn.running_var + bn.options.eps());
  const torch::Tensor conv_bias =
      conv.bias.defined() ? conv.bias : torch::zeros_like(bn.running_mean);
  FoldedConv folded;
  folded.bias = bn.bias + (conv_bias - bn.running_mean) * scale;
  folded.stride = ToVector(conv_options.stride());
  folded.padding = ToVector(get<torch::ExpandingArray<2>>(conv_options.padding()));
  folded.dilation = ToVector(conv_options.dilation());
  folded.groups = conv_options.groups();
  folded.layout = layout;
  const torch::Tensor weight = conv.weight * scale.view({-1, 1, 1, 1});
  if (layout == ConvLayout::kMkldnn) {
    folded.weight = torch::mkldnn_reorder_conv2d_weight(weight.to_mkldnn(), folded.padding,
                                                        folded.stride, folded.dilation,
                                                        folded.groups);
  } else {
    folded.weight = weight.contiguous(FormatOf(layout));
  }
  return folded;
}

}  // namespace mambabev
