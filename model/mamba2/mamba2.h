// Mamba2 block (state-spaces/mamba defaults): in_proj -> causal depthwise conv1d + SiLU over
// x|B|C -> selective state-space scan (SSD) -> gated RMSNorm -> out_proj.
// Parameter names match state-spaces/mamba's Mamba2 module so trained weights load by key:
// in_proj.weight, conv1d.weight, conv1d.bias, dt_bias, A_log, D, norm.weight, out_proj.weight.
//
// Threading: a module instance may be used by one thread at a time (LibTorch modules are not
// re-entrant during forward). It holds no state between calls.
#pragma once

#include <torch/torch.h>

#include "model/core/config.h"
#include "model/mamba2/gated_rms_norm.h"

namespace mambabev {

// The selective scan, per head h with state S (headdim x d_state):
//   S_t = exp(dt_t * A_h) * S_{t-1} + dt_t * x_t (outer) B_t
//   y_t = S_t C_t + D_h * x_t
// Shapes: x [B, L, H, P], dt [B, L, H] (already softplus'ed, > 0), A [H] (negative),
// Bm, Cm [B, L, G, N] with H % G == 0, D [H]. Returns y [B, L, H, P] in x's dtype; internal
// accumulation is fp32. Any L >= 1 is accepted (no multiple-of-chunk requirement).
torch::Tensor SsdScanSequential(const torch::Tensor& x, const torch::Tensor& dt,
                                const torch::Tensor& A, const torch::Tensor& Bm,
                                const torch::Tensor& Cm, const torch::Tensor& D);
// Chunked SSD (matrix form), differentiable; chunk_size is the block length.
torch::Tensor SsdScanChunked(const torch::Tensor& x, const torch::Tensor& dt,
                             const torch::Tensor& A, const torch::Tensor& Bm,
                             const torch::Tensor& Cm, const torch::Tensor& D, int64_t chunk_size);
// Fused CPU recurrence: one pass per (batch, head), state kept in cache, parallel over
// batch x heads. Differentiable: when autograd needs the result, a hand-written backward (a
// reverse pass of the same kind, recomputing the states from checkpoints) gives the gradients.
// CPU tensors only: inputs on another device throw c10::Error naming it.
torch::Tensor SsdScanFused(const torch::Tensor& x, const torch::Tensor& dt,
                           const torch::Tensor& A, const torch::Tensor& Bm,
                           const torch::Tensor& Cm, const torch::Tensor& D);

// The implementations a ScanPath (model/core/config.h) chooses from.
enum class ScanKernel { kSequential, kChunked, kFused };

// The kernel `path` runs on `device`, `differentiable` when autograd records the scan:
//   kSequential  the sequential reference; the chunked scan when differentiable (the reference
//                is too slow to train through)
//   kChunked     the chunked scan
//   kFused       the fused scan (its own backward when differentiable); on a device other than
//                the CPU, throws ConfigError ("mamba.scan: \"fused\" is a CPU kernel ...")
//   kAuto        the fused scan on the CPU, the chunked scan on any other device
ScanKernel ResolveScanKernel(ScanPath path, c10::DeviceType device, bool differentiable);

// Runs ResolveScanKernel(path, x's device, grad mode on and any input requiring grad).
torch::Tensor SsdScan(ScanPath path, const torch::Tensor& x, const torch::Tensor& dt,
                      const torch::Tensor& A, const torch::Tensor& Bm, const torch::Tensor& Cm,
                      const torch::Tensor& D, int64_t chunk_size);

class Mamba2Impl : public torch::nn::Module {
 public:
  // Throws ConfigError naming the field when d_model or config is unusable (non-positive sizes,
  // headdim not dividing d_inner = expand * d_model, ngroups not dividing nheads).
  // Weights: PyTorch's default Linear/Conv1d init, then ResetSsmParameters().
  Mamba2Impl(int64_t d_model, const Mamba2Config& config);

  // x: [B, L, d_model] -> [B, L, d_model]. Sequences are causal along L.
  torch::Tensor forward(const torch::Tensor& x);

  // The published initialisation from the caller's generator state (torch::manual_seed):
  // dt0 log-uniform in [1e-3, 0.1] floored at 1e-4, dt_bias = softplus^-1(dt0),
  // A_log = log(U[1, 16]), D = 1.
  void ResetSsmParameters();

  int64_t d_model() const { return d_model_; }
  int64_t d_inner() const { return d_inner_; }
  int64_t nheads() const { return nheads_; }
  const Mamba2Config& config() const { return config_; }

  torch::nn::Linear in_proj{nullptr};
  torch::nn::Conv1d conv1d{nullptr};
  torch::Tensor dt_bias, A_log, D;
  GatedRmsNorm norm{nullptr};  // child "norm" holding "norm.weight" [d_inner]
  torch::nn::Linear out_proj{nullptr};

 private:
  // Causal depthwise conv1d + SiLU over xbc [B, L, conv_dim] -> [B, L, conv_dim]: a raw CPU loop
  // for fp32 inference, torch conv1d (differentiable, any device) otherwise.
  torch::Tensor ConvSilu(const torch::Tensor& xbc);

  int64_t d_model_, d_inner_, nheads_;
  Mamba2Config config_;
};
TORCH_MODULE(Mamba2);

}  // namespace mambabev
