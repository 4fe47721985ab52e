// ResNet image backbone (torchvision layout, no avgpool/fc): the `img_backbone` of BEVFormer.
//
// Parameter and buffer names are torchvision's, so a torchvision (or BEVFormer img_backbone.*)
// state dict loads by key: conv1, bn1, layer{1..4}.{i}.conv{1,2[,3]} / bn{1,2[,3]},
// layer{k}.0.downsample.0 (1x1 conv) / downsample.1 (bn). Depth 18/34 use BasicBlock (two 3x3
// convs), 50/101 Bottleneck (1x1, 3x3, 1x1, expansion 4) with the stride on the 3x3 conv
// (torchvision v1.5).
//
// BatchNorm: in training mode it normalises with batch statistics (and updates the running ones);
// in eval mode it uses the running statistics (BEVFormer's frozen BN). PrepareForInference()
// additionally caches BN-folded copies of every conv, used by forward() only in eval mode with
// grad mode off (torch::NoGradGuard or c10::InferenceMode).
//
// Threading: one thread at a time per instance (forward and PrepareForInference are not
// re-entrant).
#pragma once

#include <torch/torch.h>

#include <vector>

#include "model/backbone/folded_conv.h"
#include "model/core/config.h"

namespace mambabev {

// Output channels of ResNet stage `stage` (1..4 = layer1..layer4 = C2..C5):
// BasicBlock (18, 34) 64 * 2^(stage-1), Bottleneck (50, 101) 256 * 2^(stage-1).
// Throws ConfigError for an unsupported depth or stage.
int64_t ResNetStageChannels(int64_t depth, int64_t stage);

// One residual block. Children: conv1, bn1, conv2, bn2 (, conv3, bn3) and, when the shape
// changes, downsample = Sequential(1x1 conv with stride, bn).
class ResidualBlockImpl : public torch::nn::Module {
 public:
  // bottleneck: 1x1 (in -> planes), 3x3 stride (planes -> planes), 1x1 (planes -> 4 * planes);
  // otherwise 3x3 stride (in -> planes), 3x3 (planes -> planes).
  ResidualBlockImpl(int64_t in_channels, int64_t planes, int64_t stride, bool bottleneck);

  // x: [B, in_channels, H, W] -> [B, out_channels, ceil(H / stride), ceil(W / stride)], through
  // the conv and BN modules (BN mode follows is_training()).
  torch::Tensor forward(const torch::Tensor& x);
  // The same through the folded copies; requires a prior Fold() (throws std::logic_error).
  torch::Tensor ForwardFolded(const torch::Tensor& x) const;

  void Fold(ConvLayout layout);
  void ClearFolded();

  // 2 * multiply-adds of this block's convs for an input of height x width; updates both to the
  // output size.
  double ConvFlops(int64_t* height, int64_t* width) const;

  int64_t out_channels() const;

 private:
  std::vector<torch::nn::Conv2d> convs_;
  std::vector<torch::nn::BatchNorm2d> norms_;
  torch::nn::Sequential downsample_{nullptr};  // (down_conv_, down_norm_) when present
  torch::nn::Conv2d down_conv_{nullptr};
  torch::nn::BatchNorm2d down_norm_{nullptr};
  std::vector<FoldedConv> folded_;  // empty unless Fold() ran; downsample last when present
};
TORCH_MODULE(ResidualBlock);

class ResNetImpl : public torch::nn::Module {
 public:
  // depth: 18 | 34 | 50 | 101. out_stages: strictly increasing, each in 1..4. Throws ConfigError
  // naming the field ("backbone_depth must be one of {18, 34, 50, 101}; was 20").
  // Initialisation (from the caller's torch::manual_seed): convs kaiming-normal, fan_out, ReLU
  // gain; BN weight 1, bias 0 (torchvision).
  ResNetImpl(int64_t depth, std::vector<int64_t> out_stages);
  // backbone_depth and backbone_out_stages of `config`.
  explicit ResNetImpl(const ModelConfig& config);

  // x: [B, 3, H, W] (any float dtype the convs hold) -> one tensor per out_stage, in order:
  // stage s has out_channels()[i] channels and stride 2^(s+1) (H / 4 for C2 ... H / 32 for C5,
  // rounded up). Outputs are standard-contiguous whatever the layout used inside. Stages after
  // the last requested one are not computed.
  // Path: training mode -> batch-statistics BN with autograd; eval with grad enabled or no cache
  // -> running-statistics BN; eval with grad off and a cache -> folded convs.
  std::vector<torch::Tensor> forward(const torch::Tensor& x);

  // Caches BN-folded copies of all convs (in `layout`) from the current weights, on their
  // current device/dtype. Call again after loading weights, .to(), or any weight update: forward
  // throws std::logic_error if a parameter or buffer changed (version or storage) since.
  // Without an argument: FastestConvLayout of the weights' device (kMkldnn on CPU).
  void PrepareForInference();
  void PrepareForInference(ConvLayout layout);
  // Drops the cache; forward then uses the unfolded eval path.
  void ClearInferenceCache();
  bool inference_ready() const { return !cache_fingerprint_.empty(); }

  // 2 * multiply-adds of every conv (stem and layers up to the last out_stage) for one image of
  // height x width pixels; BN, ReLU, pooling and additions are not counted.
  double ConvFlops(int64_t height, int64_t width) const;

  int64_t depth() const { return depth_; }
  const std::vector<int64_t>& out_stages() const { return out_stages_; }
  std::vector<int64_t> out_channels() const;

  torch::nn::Conv2d conv1{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr};
  // Stages after the last out_stage are not built (null): they would never run, and their
  // parameters would only enlarge weight files (layer4 is 75% of ResNet-18's).
  torch::nn::Sequential layer1{nullptr}, layer2{nullptr}, layer3{nullptr}, layer4{nullptr};

 private:
  // The built stages, layer1 first.
  std::vector<torch::nn::Sequential> Layers() const;
  std::vector<int64_t> WeightsFingerprint() const;
  std::vector<torch::Tensor> ForwardFolded(const torch::Tensor& x) const;

  int64_t depth_;
  std::vector<int64_t> out_stages_;
  FoldedConv stem_folded_;
  std::vector<int64_t> cache_fingerprint_;  // empty: no cache
};
TORCH_MODULE(ResNet);

}  // namespace mambabev
