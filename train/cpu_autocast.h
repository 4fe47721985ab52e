// LibTorch's CPU autocast for training (mambabev-train --autocast=bfloat16).
//
// Within a CpuAutocastScope convolutions and matrix products run in the lower precision, and the
// ops autocast keeps in float32 get float32 inputs. This LibTorch (1.13) leaves layer_norm out of
// its CPU float32 list, and its CPU layer norm refuses a bfloat16 input with float32 weights, so
// this file adds layer_norm to that list for the process (the registration runs when the
// trainer, the only user of the scope, is linked; with autocast off it changes nothing).
#pragma once

#include <torch/torch.h>

namespace mambabev {

// Autocast on for the lifetime of the object in `dtype` (kBFloat16), as Python's
// torch.autocast("cpu", dtype): then restores what was set and drops the weight casts it
// cached. A no-op for kFloat32. Scopes must not be shared by passes with and without gradients
// (a cast cached while gradients are off would cut the weights out of the next pass's graph).
// Threading: autocast state is per thread; a scope affects only the thread that made it.
class CpuAutocastScope {
 public:
  explicit CpuAutocastScope(torch::ScalarType dtype);
  ~CpuAutocastScope();
  CpuAutocastScope(const CpuAutocastScope&) = delete;
  CpuAutocastScope& operator=(const CpuAutocastScope&) = delete;

 private:
  const bool enabled_;
  const bool was_enabled_;
  const torch::ScalarType was_dtype_;
};

}  // namespace mambabev
