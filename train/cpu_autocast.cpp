#include "train/cpu_autocast.h"

#include <ATen/autocast_mode.h>
#include <torch/library.h>

namespace mambabev {
namespace {

// aten::layer_norm under CPU autocast: in float32, as autocast's float32 ops run.
at::Tensor LayerNormInFloat32(const at::Tensor& input, at::IntArrayRef normalized_shape,
                              const c10::optional<at::Tensor>& weight,
                              const c10::optional<at::Tensor>& bias, double eps,
                              bool cudnn_enable) {
  c10::impl::ExcludeDispatchKeyGuard no_autocast(c10::DispatchKey::AutocastCPU);
  const auto to_float = [](const c10::optional<at::Tensor>& t) -> c10::optional<at::Tensor> {
    if (!t.has_value() || !t->defined()) return t;
    return at::autocast::cached_cast(at::kFloat, *t, c10::DeviceType::CPU);
  };
  return at::layer_norm(at::autocast::cached_cast(at::kFloat, input, c10::DeviceType::CPU),
                        normalized_shape, to_float(weight), to_float(bias), eps, cudnn_enable);
}

TORCH_LIBRARY_IMPL(aten, AutocastCPU, m) {
  m.impl("layer_norm", TORCH_FN(LayerNormInFloat32));
}

}  // namespace

CpuAutocastScope::CpuAutocastScope(torch::ScalarType dtype)
    : enabled_(dtype != torch::kFloat32),
      was_enabled_(at::autocast::is_cpu_enabled()),
      was_dtype_(at::autocast::get_autocast_cpu_dtype()) {
  if (!enabled_) return;
  at::autocast::set_cpu_enabled(true);
  at::autocast::set_autocast_cpu_dtype(dtype);
  at::autocast::increment_nesting();
}

CpuAutocastScope::~CpuAutocastScope() {
  if (!enabled_) return;
  if (at::autocast::decrement_nesting() == 0) at::autocast::clear_cache();
  at::autocast::set_cpu_enabled(was_enabled_);
  at::autocast::set_autocast_cpu_dtype(was_dtype_);
}

}  // namespace mambabev
