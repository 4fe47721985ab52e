// SsdScanFused: the scan recurrence as a raw-loop CPU kernel. One task per (batch, head) walks t
// with its state in a local buffer of d_state x headdim floats (32 KiB at the defaults, L1/L2
// resident). The state is stored n-major so the innermost loop runs over headdim: contiguous,
// free of reductions and of aliasing (restrict), hence auto-vectorised at -O3 with no
// reassociation of float sums. kTimeBlock consecutive steps are applied per pass over the state,
// so each state element is loaded and stored once per block instead of once per step.
// Backward (FusedScanFunction, used when autograd needs the scan on CPU): the same walk in
// reverse with the state's gradient G = dL/dS_t in a local buffer. The states it needs are
// recomputed per block of kCheckpointSteps from checkpoints the forward's replay stores at every
// block start, so memory is (L / kCheckpointSteps + kCheckpointSteps) x d_state x headdim floats
// per task instead of L x d_state x headdim. The reductions over headdim are `omp simd`
// reductions (vectorised; the float sums are reassociated across SIMD lanes).
// ISA: with GCC 12+ on x86-64, ScanHead and BackwardHead are compiled twice (target_clones), for
// baseline x86-64 and for x86-64-v3 (AVX2 + FMA), and the loader picks one from cpuid, so the
// same binary runs on any x86-64 CPU; elsewhere they are compiled once for the build's target.
#include <ATen/Parallel.h>

#include <cmath>
#include <vector>

#include "model/mamba2/mamba2.h"
#include "model/mamba2/ssd_scan_checks.h"

namespace mambabev {
namespace {

constexpr int kTimeBlock = 4;

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 12
#define MAMBABEV_SCAN_ISA_CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define MAMBABEV_SCAN_ISA_CLONES
#endif

// One (batch, head)'s slice of the inputs, as raw pointers with strides in floats. x, b, c and y
// rows are contiguous (unit stride along p or n).
struct HeadScan {
  const float* x;   // x[t * x_stride + p]
  const float* dt;  // dt[t * dt_stride]
  const float* b;   // b[t * b_stride + n]
  const float* c;   // c[t * c_stride + n]
  float* y;         // y[t * y_stride + p]
  int64_t x_stride, dt_stride, b_stride, c_stride, y_stride;
  float a, d;  // A_h (negative) and D_h
  int64_t length, headdim, d_state;
};

// Applies steps t0 .. t0 + kSteps - 1 to state [d_state, headdim] and writes their outputs.
// u and acc are scratch of kSteps x headdim floats.
template <int kSteps>
inline void ScanSteps(const HeadScan& h, int64_t t0, float* __restrict state, float* __restrict u,
                      float* __restrict acc) {
  const int64_t pdim = h.headdim;
  float decay[kSteps];
  const float* b_rows[kSteps];
  const float* c_rows[kSteps];
  for (int k = 0; k < kSteps; ++k) {
    const int64_t t = t0 + k;
    const float dt = h.dt[t * h.dt_stride];
    decay[k] = std::exp(dt * h.a);
    const float* x_t = h.x + t * h.x_stride;
    for (int64_t p = 0; p < pdim; ++p) {
      u[k * pdim + p] = dt * x_t[p];
      acc[k * pdim + p] = 0.0f;
    }
    b_rows[k] = h.b + t * h.b_stride;
    c_rows[k] = h.c + t * h.c_stride;
  }
  for (int64_t n = 0; n < h.d_state; ++n) {
    float b_n[kSteps], c_n[kSteps];
    for (int k = 0; k < kSteps; ++k) {
      b_n[k] = b_rows[k][n];
      c_n[k] = c_rows[k][n];
    }
    float* __restrict s_row = state + n * pdim;
    for (int64_t p = 0; p < pdim; ++p) {
      float s = s_row[p];
      for (int k = 0; k < kSteps; ++k) {
        s = s * decay[k] + u[k * pdim + p] * b_n[k];
        acc[k * pdim + p] += s * c_n[k];
      }
      s_row[p] = s;
    }
  }
  for (int k = 0; k < kSteps; ++k) {
    const float* x_t = h.x + (t0 + k) * h.x_stride;
    float* y_t = h.y + (t0 + k) * h.y_stride;
    for (int64_t p = 0; p < pdim; ++p) y_t[p] = acc[k * pdim + p] + h.d * x_t[p];
  }
}

// scratch: d_state * headdim + 2 * kTimeBlock * headdim floats.
MAMBABEV_SCAN_ISA_CLONES void ScanHead(const HeadScan& h, float* scratch) {
  float* state = scratch;
  float* u = state + h.d_state * h.headdim;
  float* acc = u + kTimeBlock * h.headdim;
  std::fill(state, state + h.d_state * h.headdim, 0.0f);
  int64_t t = 0;
  for (; t + kTimeBlock <= h.length; t += kTimeBlock) ScanSteps<kTimeBlock>(h, t, state, u, acc);
  for (; t < h.length; ++t) ScanSteps<1>(h, t, state, u, acc);
}

// One (batch, head)'s gradients: dx, ddt in place of the input's layout; db, dc per head (the
// caller sums a group's heads); da, dd this task's share of A_h's and D_h's gradients.
struct HeadGrad {
  const float* gy;  // gy[t * gy_stride + p]: dL/dy
  float* dx;        // dx[t * dx_stride + p]
  float* ddt;       // ddt[t * ddt_stride]
  float* db;        // db[t * bc_stride + n]
  float* dc;        // dc[t * bc_stride + n]
  int64_t gy_stride, dx_stride, ddt_stride, bc_stride;
  double da, dd;
};

constexpr int64_t kCheckpointSteps = 64;

// state <- exp(dt_t A) state + dt_t x_t (outer) B_t for t in [t0, t1); after each step the new
// state is copied to out + (t - t0) * d_state * headdim when out is not null.
inline void AdvanceState(const HeadScan& h, int64_t t0, int64_t t1, float* __restrict state,
                         float* __restrict out) {
  const int64_t pdim = h.headdim, size = h.d_state * pdim;
  for (int64_t t = t0; t < t1; ++t) {
    const float dt = h.dt[t * h.dt_stride];
    const float decay = std::exp(dt * h.a);
    const float* x_t = h.x + t * h.x_stride;
    const float* b_t = h.b + t * h.b_stride;
    for (int64_t n = 0; n < h.d_state; ++n) {
      float* __restrict s_row = state + n * pdim;
      const float b_n = b_t[n];
      for (int64_t p = 0; p < pdim; ++p) s_row[p] = s_row[p] * decay + dt * x_t[p] * b_n;
    }
    if (out) std::copy(state, state + size, out + (t - t0) * size);
  }
}

// One reverse step at t. s = S_t, s_prev = S_{t-1}; g holds decay_{t+1} G_{t+1} on entry and
// decay_t G_t on exit; du is scratch of headdim floats.
inline void BackwardStep(const HeadScan& h, HeadGrad& g_out, int64_t t, const float* __restrict s,
                         const float* __restrict s_prev, float* __restrict g,
                         float* __restrict du) {
  const int64_t pdim = h.headdim;
  const float dt = h.dt[t * h.dt_stride];
  const float decay = std::exp(dt * h.a);
  const float* __restrict x_t = h.x + t * h.x_stride;
  const float* __restrict gy_t = g_out.gy + t * g_out.gy_stride;
  const float* b_t = h.b + t * h.b_stride;
  const float* c_t = h.c + t * h.c_stride;
  std::fill(du, du + pdim, 0.0f);
  float d_decay = 0.0f;
  for (int64_t n = 0; n < h.d_state; ++n) {
    float* __restrict g_row = g + n * pdim;
    const float* __restrict s_row = s + n * pdim;
    const float* __restrict sp_row = s_prev + n * pdim;
    const float b_n = b_t[n], c_n = c_t[n];
    float dc_n = 0.0f, db_n = 0.0f, dec = 0.0f;
#pragma omp simd reduction(+ : dc_n, db_n, dec)
    for (int64_t p = 0; p < pdim; ++p) {
      const float g_tp = g_row[p] + c_n * gy_t[p];  // dL/dS_t[n, p]
      dc_n += gy_t[p] * s_row[p];
      db_n += g_tp * dt * x_t[p];
      du[p] += g_tp * b_n;
      dec += g_tp * sp_row[p];
      g_row[p] = g_tp * decay;
    }
    g_out.dc[t * g_out.bc_stride + n] = dc_n;
    g_out.db[t * g_out.bc_stride + n] = db_n;
    d_decay += dec;
  }
  float d_dt = d_decay * decay * h.a, d_skip = 0.0f;
  float* __restrict dx_t = g_out.dx + t * g_out.dx_stride;
#pragma omp simd reduction(+ : d_dt, d_skip)
  for (int64_t p = 0; p < pdim; ++p) {
    dx_t[p] = h.d * gy_t[p] + dt * du[p];
    d_dt += du[p] * x_t[p];
    d_skip += gy_t[p] * x_t[p];
  }
  g_out.ddt[t * g_out.ddt_stride] = d_dt;
  g_out.da += static_cast<double>(d_decay) * decay * dt;
  g_out.dd += d_skip;
}

// The scratch BackwardHead needs, in floats: checkpoints, one block of states, a working state,
// the state gradient and du.
int64_t BackwardScratchFloats(int64_t length, int64_t d_state, int64_t headdim) {
  const int64_t blocks = (length + kCheckpointSteps - 1) / kCheckpointSteps;
  return (blocks + kCheckpointSteps + 3) * d_state * headdim + headdim;
}

// Accumulates one (batch, head)'s gradients into g_out. scratch: BackwardScratchFloats floats.
MAMBABEV_SCAN_ISA_CLONES void BackwardHead(const HeadScan& h, HeadGrad& g_out, float* scratch) {
  const int64_t size = h.d_state * h.headdim;
  const int64_t blocks = (h.length + kCheckpointSteps - 1) / kCheckpointSteps;
  float* checkpoints = scratch;                 // [blocks][size]: the state entering each block
  float* states = checkpoints + blocks * size;  // [kCheckpointSteps + 1][size]: S_{t0 - 1 + i}
  float* work = states + (kCheckpointSteps + 1) * size;
  float* g = work + size;
  float* du = g + size;
  std::fill(work, work + size, 0.0f);
  for (int64_t k = 0; k < blocks; ++k) {
    std::copy(work, work + size, checkpoints + k * size);
    AdvanceState(h, k * kCheckpointSteps, std::min(h.length, (k + 1) * kCheckpointSteps), work,
                 nullptr);
  }
  std::fill(g, g + size, 0.0f);
  for (int64_t k = blocks - 1; k >= 0; --k) {
    const int64_t t0 = k * kCheckpointSteps, t1 = std::min(h.length, t0 + kCheckpointSteps);
    std::copy(checkpoints + k * size, checkpoints + (k + 1) * size, states);
    std::copy(states, states + size, work);
    AdvanceState(h, t0, t1, work, states + size);
    for (int64_t t = t1 - 1; t >= t0; --t) {
      const int64_t i = t - t0 + 1;
      BackwardStep(h, g_out, t, states + i * size, states + (i - 1) * size, g, du);
    }
  }
}

// Returns t as fp32 with a unit innermost stride, copying only when needed.
torch::Tensor AsFloatRows(const torch::Tensor& t) {
  torch::Tensor f = t.to(torch::kFloat);
  return f.stride(-1) == 1 ? f : f.contiguous();
}

// The scan's inputs as fp32 tensors the kernels can walk (unit innermost strides).
struct FloatInputs {
  torch::Tensor x, dt, b, c, a, d;
  FloatInputs(const torch::Tensor& x_in, const torch::Tensor& dt_in, const torch::Tensor& a_in,
              const torch::Tensor& b_in, const torch::Tensor& c_in, const torch::Tensor& d_in)
      : x(AsFloatRows(x_in)),
        dt(dt_in.to(torch::kFloat)),
        b(AsFloatRows(b_in)),
        c(AsFloatRows(c_in)),
        a(a_in.to(torch::kFloat).contiguous()),
        d(d_in.to(torch::kFloat).contiguous()) {}
  int64_t batch() const { return x.size(0); }
  int64_t heads() const { return x.size(2); }

  // Batch b's head h; y (output rows like x's) may be null for the backward.
  HeadScan Head(int64_t bi, int64_t h, float* y, int64_t y_stride) const {
    const int64_t per_group = heads() / b.size(2), g = h / per_group;
    HeadScan scan;
    scan.x = x.data_ptr<float>() + bi * x.stride(0) + h * x.stride(2);
    scan.dt = dt.data_ptr<float>() + bi * dt.stride(0) + h * dt.stride(2);
    scan.b = b.data_ptr<float>() + bi * b.stride(0) + g * b.stride(2);
    scan.c = c.data_ptr<float>() + bi * c.stride(0) + g * c.stride(2);
    scan.y = y;
    scan.x_stride = x.stride(1);
    scan.dt_stride = dt.stride(1);
    scan.b_stride = b.stride(1);
    scan.c_stride = c.stride(1);
    scan.y_stride = y_stride;
    scan.a = a.data_ptr<float>()[h];
    scan.d = d.data_ptr<float>()[h];
    scan.length = x.size(1);
    scan.headdim = x.size(3);
    scan.d_state = b.size(3);
    return scan;
  }
};

// y [B, L, H, P] fp32 (contiguous).
torch::Tensor FusedForward(const FloatInputs& in) {
  const int64_t heads = in.heads(), headdim = in.x.size(3), d_state = in.b.size(3);
  torch::Tensor y = torch::empty({in.batch(), in.x.size(1), heads, headdim}, in.x.options());
  float* y_ptr = y.data_ptr<float>();
  const int64_t scratch_floats = d_state * headdim + 2 * kTimeBlock * headdim;
  at::parallel_for(0, in.batch() * heads, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> scratch(scratch_floats);
    for (int64_t i = begin; i < end; ++i) {
      const int64_t b = i / heads, h = i % heads;
      float* y_head = y_ptr + b * y.stride(0) + h * y.stride(2);
      ScanHead(in.Head(b, h, y_head, y.stride(1)), scratch.data());
    }
  });
  return y;
}

// The gradients of the six inputs, each in its input's dtype, for dL/dy = grad_y.
torch::autograd::variable_list FusedBackward(const torch::Tensor& x, const torch::Tensor& dt,
                                             const torch::Tensor& A, const torch::Tensor& Bm,
                                             const torch::Tensor& Cm, const torch::Tensor& D,
                                             const torch::Tensor& grad_y) {
  const FloatInputs in(x, dt, A, Bm, Cm, D);
  const torch::Tensor gy = AsFloatRows(grad_y);
  const int64_t batch = in.batch(), length = x.size(1), heads = in.heads();
  const int64_t headdim = x.size(3), groups = Bm.size(2), d_state = Bm.size(3);
  const auto opts = in.x.options();
  torch::Tensor dx = torch::empty({batch, length, heads, headdim}, opts);
  torch::Tensor ddt = torch::empty({batch, length, heads}, opts);
  // Per head; a group's heads are summed below (they share B and C).
  torch::Tensor db = torch::empty({batch, length, heads, d_state}, opts);
  torch::Tensor dc = torch::empty({batch, length, heads, d_state}, opts);
  torch::Tensor da = torch::empty({batch, heads}, opts.dtype(torch::kDouble));
  torch::Tensor dd = torch::empty({batch, heads}, opts.dtype(torch::kDouble));
  const int64_t scratch_floats = BackwardScratchFloats(length, d_state, headdim);
  at::parallel_for(0, batch * heads, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> scratch(scratch_floats);
    for (int64_t i = begin; i < end; ++i) {
      const int64_t b = i / heads, h = i % heads;
      HeadGrad g;
      g.gy = gy.data_ptr<float>() + b * gy.stride(0) + h * gy.stride(2);
      g.dx = dx.data_ptr<float>() + b * dx.stride(0) + h * dx.stride(2);
      g.ddt = ddt.data_ptr<float>() + b * ddt.stride(0) + h * ddt.stride(2);
      g.db = db.data_ptr<float>() + b * db.stride(0) + h * db.stride(2);
      g.dc = dc.data_ptr<float>() + b * dc.stride(0) + h * dc.stride(2);
      g.gy_stride = gy.stride(1);
      g.dx_stride = dx.stride(1);
      g.ddt_stride = ddt.stride(1);
      g.bc_stride = db.stride(1);
      g.da = g.dd = 0.0;
      BackwardHead(in.Head(b, h, nullptr, 0), g, scratch.data());
      da.data_ptr<double>()[i] = g.da;
      dd.data_ptr<double>()[i] = g.dd;
    }
  });
  const int64_t per_group = heads / groups;
  return {dx.to(x.scalar_type()),
          ddt.to(dt.scalar_type()),
          da.sum(0).to(A.scalar_type()),
          db.view({batch, length, groups, per_group, d_state}).sum(3).to(Bm.scalar_type()),
          dc.view({batch, length, groups, per_group, d_state}).sum(3).to(Cm.scalar_type()),
          dd.sum(0).to(D.scalar_type())};
}

// The fused scan as an autograd node: the forward kernel, and FusedBackward from the saved inputs.
class FusedScanFunction : public torch::autograd::Function<FusedScanFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x,
                               const torch::Tensor& dt, const torch::Tensor& A,
                               const torch::Tensor& Bm, const torch::Tensor& Cm,
                               const torch::Tensor& D) {
    ctx->save_for_backward({x, dt, A, Bm, Cm, D});
    return FusedForward(FloatInputs(x, dt, A, Bm, Cm, D)).to(x.scalar_type());
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grad_outputs) {
    const torch::autograd::variable_list s = ctx->get_saved_variables();
    return FusedBackward(s[0], s[1], s[2], s[3], s[4], s[5], grad_outputs[0]);
  }
};

}  // namespace

torch::Tensor SsdScanFused(const torch::Tensor& x, const torch::Tensor& dt, const torch::Tensor& A,
                           const torch::Tensor& Bm, const torch::Tensor& Cm, const torch::Tensor& D) {
  CheckScanInputs("SsdScanFused", x, dt, A, Bm, Cm, D);
  TORCH_CHECK(x.device().is_cpu(), "SsdScanFused: the fused scan is a CPU kernel; the inputs are on ",
              x.device());
  const bool needs_grad = torch::GradMode::is_enabled() &&
                          (x.requires_grad() || dt.requires_grad() || A.requires_grad() ||
                           Bm.requires_grad() || Cm.requires_grad() || D.requires_grad());
  if (needs_grad) return FusedScanFunction::apply(x, dt, A, Bm, Cm, D);
  return FusedForward(FloatInputs(x, dt, A, Bm, Cm, D)).to(x.scalar_type());
}

}  // namespace mambabev
