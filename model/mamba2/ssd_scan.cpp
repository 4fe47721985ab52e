// The reference and chunked (SSD matrix form) scans, and the dispatch. The fused CPU kernel is in
// ssd_scan_fused.cpp.
#include <limits>
#include <string>
#include <vector>

#include "model/mamba2/mamba2.h"
#include "model/mamba2/ssd_scan_checks.h"

namespace mambabev {
namespace {

bool AnyRequiresGrad(std::initializer_list<const torch::Tensor*> tensors) {
  for (const torch::Tensor* t : tensors) {
    if (t->requires_grad()) return true;
  }
  return false;
}

// a: [..., Q]. Returns [..., Q, Q] with out[i, j] = a[j+1] + ... + a[i] for j <= i (0 on the
// diagonal) and -inf above it. Each entry is summed directly rather than as a difference of
// cumulative sums, so it stays accurate when the cumulative sums grow large.
torch::Tensor SegmentSum(const torch::Tensor& a) {
  const int64_t q = a.size(-1);
  const auto bool_opts = torch::TensorOptions().dtype(torch::kBool).device(a.device());
  const torch::Tensor strictly_lower = torch::ones({q, q}, bool_opts).tril(-1);
  const torch::Tensor lower = torch::ones({q, q}, bool_opts).tril(0);
  std::vector<int64_t> expanded(a.sizes().begin(), a.sizes().end());
  expanded.push_back(q);
  // terms[..., k, j] = a[k] where k > j.
  const torch::Tensor terms = a.unsqueeze(-1).expand(expanded).masked_fill(~strictly_lower, 0.0);
  return terms.cumsum(-2).masked_fill(~lower, -std::numeric_limits<float>::infinity());
}

}  // namespace

void CheckScanInputs(const char* caller, const torch::Tensor& x, const torch::Tensor& dt,
                     const torch::Tensor& A, const torch::Tensor& Bm, const torch::Tensor& Cm,
                     const torch::Tensor& D) {
  TORCH_CHECK(x.dim() == 4, caller, ": x must be [B, L, H, P]; was ", x.sizes());
  const int64_t batch = x.size(0), length = x.size(1), heads = x.size(2);
  TORCH_CHECK(length >= 1, caller, ": sequence length L must be >= 1; was ", length);
  TORCH_CHECK(dt.sizes() == torch::IntArrayRef({batch, length, heads}), caller,
              ": dt must be [B, L, H] = [", batch, ", ", length, ", ", heads, "]; was ",
              dt.sizes());
  TORCH_CHECK(A.sizes() == torch::IntArrayRef({heads}), caller, ": A must be [H] = [", heads,
              "]; was ", A.sizes());
  TORCH_CHECK(D.sizes() == torch::IntArrayRef({heads}), caller, ": D must be [H] = [", heads,
              "]; was ", D.sizes());
  TORCH_CHECK(Bm.dim() == 4 && Bm.size(0) == batch && Bm.size(1) == length, caller,
              ": Bm must be [B, L, G, N] with B = ", batch, ", L = ", length, "; was ", Bm.sizes());
  TORCH_CHECK(Cm.sizes() == Bm.sizes(), caller, ": Cm must have Bm's shape ", Bm.sizes(), "; was ",
              Cm.sizes());
  TORCH_CHECK(Bm.size(2) >= 1 && heads % Bm.size(2) == 0, caller,
              ": the group count G = ", Bm.size(2), " must divide the head count H = ", heads);
  for (const torch::Tensor* t : {&dt, &A, &Bm, &Cm, &D}) {
    TORCH_CHECK(t->device() == x.device(), caller, ": all inputs must be on x's device ",
                x.device(), "; found one on ", t->device());
  }
}

torch::Tensor SsdScanSequential(const torch::Tensor& x, const torch::Tensor& dt,
                                const torch::Tensor& A, const torch::Tensor& Bm,
                                const torch::Tensor& Cm, const torch::Tensor& D) {
  CheckScanInputs("SsdScanSequential", x, dt, A, Bm, Cm, D);
  const int64_t batch = x.size(0), length = x.size(1), heads = x.size(2), headdim = x.size(3);
  const int64_t groups = Bm.size(2), d_state = Bm.size(3), per_group = heads / groups;
  const torch::Tensor xf = x.to(torch::kFloat), dtf = dt.to(torch::kFloat);
  const torch::Tensor bf = Bm.to(torch::kFloat), cf = Cm.to(torch::kFloat);
  const torch::Tensor af = A.to(torch::kFloat).view({1, groups, per_group, 1, 1});
  // State per (batch, group, head in group): [headdim, d_state].
  torch::Tensor state = torch::zeros({batch, groups, per_group, headdim, d_state}, xf.options());
  std::vector<torch::Tensor> ys;
  ys.reserve(length);
  for (int64_t t = 0; t < length; ++t) {
    const torch::Tensor dt_t = dtf.select(1, t).view({batch, groups, per_group, 1, 1});
    const torch::Tensor x_t = xf.select(1, t).view({batch, groups, per_group, headdim, 1});
    const torch::Tensor b_t = bf.select(1, t).view({batch, groups, 1, 1, d_state});
    const torch::Tensor c_t = cf.select(1, t).view({batch, groups, 1, d_state, 1});
    state = state * torch::exp(dt_t * af) + (dt_t * x_t) * b_t;
    ys.push_back(torch::matmul(state, c_t).view({batch, heads, headdim}));
  }
  const torch::Tensor y = torch::stack(ys, 1) + xf * D.to(torch::kFloat).view({1, 1, heads, 1});
  return y.to(x.scalar_type());
}

torch::Tensor SsdScanChunked(const torch::Tensor& x, const torch::Tensor& dt,
                             const torch::Tensor& A, const torch::Tensor& Bm,
                             const torch::Tensor& Cm, const torch::Tensor& D, int64_t chunk_size) {
  CheckScanInputs("SsdScanChunked", x, dt, A, Bm, Cm, D);
  TORCH_CHECK(chunk_size >= 1, "SsdScanChunked: chunk_size must be >= 1; was ", chunk_size);
  const int64_t batch = x.size(0), length = x.size(1), heads = x.size(2), headdim = x.size(3);
  const int64_t groups = Bm.size(2), d_state = Bm.size(3), per_group = heads / groups;
  const int64_t q = chunk_size, chunks = (length + q - 1) / q, pad = chunks * q - length;
  // Padding with dt = 0 (and x = B = C = 0) leaves the state unchanged; padded outputs are cut.
  const torch::Tensor xf = torch::constant_pad_nd(x.to(torch::kFloat), {0, 0, 0, 0, 0, pad});
  const torch::Tensor dtf = torch::constant_pad_nd(dt.to(torch::kFloat), {0, 0, 0, pad});
  const torch::Tensor bf = torch::constant_pad_nd(Bm.to(torch::kFloat), {0, 0, 0, 0, 0, pad});
  const torch::Tensor cf = torch::constant_pad_nd(Cm.to(torch::kFloat), {0, 0, 0, 0, 0, pad});

  // Chunked layouts: heads as [groups, per_group], time as [chunks, q].
  const torch::Tensor x_dt = (xf * dtf.unsqueeze(-1))
                                 .view({batch, chunks, q, groups, per_group, headdim})
                                 .permute({0, 3, 4, 1, 2, 5});  // [b, g, hg, c, q, p]
  const torch::Tensor b_c = bf.view({batch, chunks, q, groups, d_state})
                                .permute({0, 3, 1, 2, 4})
                                .unsqueeze(2);  // [b, g, 1, c, q, n]
  const torch::Tensor c_c = cf.view({batch, chunks, q, groups, d_state})
                                .permute({0, 3, 1, 2, 4})
                                .unsqueeze(2);  // [b, g, 1, c, q, n]
  const torch::Tensor a_dt = (dtf * A.to(torch::kFloat))
                                 .view({batch, chunks, q, groups, per_group})
                                 .permute({0, 3, 4, 1, 2});  // [b, g, hg, c, q]
  const torch::Tensor a_cumsum = a_dt.cumsum(-1);            // [b, g, hg, c, q]
  // decay[i, j] = exp(a[j+1] + ... + a[i]): how much of step j's input survives at step i.
  const torch::Tensor decay = SegmentSum(a_dt).exp();  // [b, g, hg, c, q, q]

  // 1. Outputs from inputs of the same chunk.
  const torch::Tensor scores = torch::matmul(c_c, b_c.transpose(-1, -2));  // [b, g, 1, c, q, q]
  const torch::Tensor y_diag = torch::matmul(scores * decay, x_dt);        // [b, g, hg, c, q, p]
  // 2. Each chunk's final state from its own inputs: decay to the chunk end is decay's last row.
  const torch::Tensor to_end = decay.select(-2, q - 1).unsqueeze(-1);  // [b, g, hg, c, q, 1]
  const torch::Tensor chunk_states =
      torch::matmul((x_dt * to_end).transpose(-1, -2), b_c);  // [b, g, hg, c, p, n]
  // 3. Recurrence across chunks: the state entering each chunk.
  const torch::Tensor chunk_decay = a_cumsum.select(-1, q - 1).exp();  // [b, g, hg, c]
  torch::Tensor state = torch::zeros({batch, groups, per_group, headdim, d_state}, xf.options());
  std::vector<torch::Tensor> entering;
  entering.reserve(chunks);
  for (int64_t c = 0; c < chunks; ++c) {
    entering.push_back(state);
    state =
        state * chunk_decay.select(3, c).unsqueeze(-1).unsqueeze(-1) + chunk_states.select(3, c);
  }
  const torch::Tensor states_in = torch::stack(entering, 3);  // [b, g, hg, c, p, n]
  // 4. Outputs from the entering state, decayed to each step of the chunk.
  const torch::Tensor y_off = torch::matmul(c_c, states_in.transpose(-1, -2)) *
                              a_cumsum.exp().unsqueeze(-1);  // [b, g, hg, c, q, p]

  const torch::Tensor y = (y_diag + y_off)
                              .permute({0, 3, 4, 1, 2, 5})
                              .reshape({batch, chunks * q, heads, headdim})
                              .narrow(1, 0, length);
  const torch::Tensor skip = xf.narrow(1, 0, length) * D.to(torch::kFloat).view({1, 1, heads, 1});
  return (y + skip).to(x.scalar_type());
}

ScanKernel ResolveScanKernel(ScanPath path, c10::DeviceType device, bool differentiable) {
  const bool cpu = device == c10::DeviceType::CPU;
  switch (path) {
    case ScanPath::kSequential:
      return differentiable ? ScanKernel::kChunked : ScanKernel::kSequential;
    case ScanPath::kChunked:
      return ScanKernel::kChunked;
    case ScanPath::kFused:
      if (!cpu) {
        throw ConfigError(std::string("mamba.scan: \"fused\" is a CPU kernel and cannot run on ") +
                          c10::DeviceTypeName(device, /*lower_case=*/true) +
                          "; \"auto\" runs it on a CPU and the chunked scan elsewhere");
      }
      return ScanKernel::kFused;
    case ScanPath::kAuto:
      return cpu ? ScanKernel::kFused : ScanKernel::kChunked;
  }
  throw ConfigError("mamba.scan: unknown ScanPath " + std::to_string(static_cast<int>(path)));
}

torch::Tensor SsdScan(ScanPath path, const torch::Tensor& x, const torch::Tensor& dt,
                      const torch::Tensor& A, const torch::Tensor& Bm, const torch::Tensor& Cm,
                      const torch::Tensor& D, int64_t chunk_size) {
  const bool differentiable =
      torch::GradMode::is_enabled() && AnyRequiresGrad({&x, &dt, &A, &Bm, &Cm, &D});
  switch (ResolveScanKernel(path, x.device().type(), differentiable)) {
    case ScanKernel::kSequential:
      return SsdScanSequential(x, dt, A, Bm, Cm, D);
    case ScanKernel::kChunked:
      return SsdScanChunked(x, dt, A, Bm, Cm, D, chunk_size);
    case ScanKernel::kFused:
      return SsdScanFused(x, dt, A, Bm, Cm, D);
  }
  TORCH_CHECK(false, "SsdScan: unknown ScanKernel");
}

}  // namespace mambabev
