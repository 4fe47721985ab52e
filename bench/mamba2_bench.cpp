// RunMamba2Suite: the selective scan (sequential reference vs the fused CPU kernel, and fused vs
// the chunked SSD, for inference and, on a CPU, for a training step) and the whole Mamba2 block, at the shapes of TemporalMamba on the tiny preset
// (d_model 256: 8 heads x headdim 64, d_state 128, one group; L = 2500 = 50 x 50 BEV cells).
// On CUDA the fast scan is the chunked SSD (the fused kernel is CPU code) and the block runs in
// ctx.dtype; the scan's inputs stay float32 (it computes in float32 whatever it is given).
#include <cmath>
#include <vector>

#include "bench/suites.h"
#include "model/mamba2/mamba2.h"

namespace mambabev::bench {
namespace {

constexpr int64_t kDModel = 256;
constexpr int64_t kBatch = 1;
constexpr int64_t kLongLength = 40000;

struct ScanInputs {
  torch::Tensor x, dt, A, Bm, Cm, D;

  ScanInputs To(const torch::Device& device) const {
    return {x.to(device), dt.to(device), A.to(device), Bm.to(device), Cm.to(device), D.to(device)};
  }
};

// Inputs with the statistics of a freshly initialised block: dt log-uniform in [1e-3, 0.1],
// A in [-16, -1], unit-variance x, B, C.
ScanInputs MakeScanInputs(int64_t length, const Mamba2Config& c) {
  const int64_t heads = 2 * kDModel / c.headdim;
  ScanInputs in;
  in.x = torch::randn({kBatch, length, heads, c.headdim});
  in.dt = torch::exp(torch::empty({kBatch, length, heads}).uniform_(std::log(1e-3), std::log(0.1)));
  in.A = -torch::empty({heads}).uniform_(1.0, 16.0);
  in.Bm = torch::randn({kBatch, length, c.ngroups, c.d_state});
  in.Cm = torch::randn({kBatch, length, c.ngroups, c.d_state});
  in.D = torch::ones({heads});
  return in;
}

double MaxAbsDiff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<double>();
}

// The fast scan of a device (fused on a CPU, chunked elsewhere) against the reference.
struct FastScan {
  const char* name;
  double ms;
  double max_abs_diff;  // against the sequential reference
};

void PrintScanRecord(const BenchContext& ctx, int64_t length, double sequential_ms,
                     const FastScan& fast) {
  Record("mamba2_scan")
      .Add("L", length)
      .Add("device", ctx.device.str())
      .Add("sequential_ms", sequential_ms)
      .Add("fast_ms", fast.ms)
      .Add("fast", fast.name)
      .Add("speedup", sequential_ms / fast.ms)
      .Add("max_abs_diff", fast.max_abs_diff)
      .Print();
}

// The fused scan against the chunked SSD at one length: their times, the fused scan's speedup
// and their outputs' difference, named `diff_key`.
void PrintPathsRecord(const char* bench, int64_t length, const Mamba2Config& c, double fused_ms,
                      double chunked_ms, const char* diff_key, double diff) {
  Record(bench)
      .Add("L", length)
      .Add("chunk_size", c.chunk_size)
      .Add("fused_ms", fused_ms)
      .Add("chunked_ms", chunked_ms)
      .Add("fused_speedup", chunked_ms / fused_ms)
      .Add(diff_key, diff)
      .Print();
}

void BenchScan(const BenchContext& ctx, int64_t length, const Mamba2Config& c) {
  const ScanInputs in = MakeScanInputs(length, c).To(ctx.device);
  torch::Tensor seq, fused, chunked;
  // The reference is slow (one tensor op per step); at L = 40000 it is timed once.
  const int seq_repeats = length >= kLongLength ? 1 : std::min(ctx.repeats, 3);
  const double seq_ms = DeviceMedianMs(
      ctx, [&] { seq = SsdScanSequential(in.x, in.dt, in.A, in.Bm, in.Cm, in.D); }, seq_repeats);
  const double chunked_ms = DeviceMedianMs(
      ctx, [&] { chunked = SsdScanChunked(in.x, in.dt, in.A, in.Bm, in.Cm, in.D, c.chunk_size); },
      ctx.repeats);
  if (!ctx.device.is_cpu()) {
    PrintScanRecord(ctx, length, seq_ms, {"chunked", chunked_ms, MaxAbsDiff(chunked, seq)});
    return;
  }
  const double fused_ms =
      MedianMs([&] { fused = SsdScanFused(in.x, in.dt, in.A, in.Bm, in.Cm, in.D); },
               ctx.repeats);
  PrintScanRecord(ctx, length, seq_ms, {"fused", fused_ms, MaxAbsDiff(fused, seq)});
  PrintPathsRecord("mamba2_scan_paths", length, c, fused_ms, chunked_ms, "chunked_max_abs_diff",
                   MaxAbsDiff(chunked, seq));
}

// One training step of the scan on a CPU: forward and backward of sum(y * w) with every input
// requiring grad, through the chunked SSD and through the fused scan's autograd node.
void BenchScanTraining(const BenchContext& ctx, int64_t length, const Mamba2Config& c) {
  const ScanInputs base = MakeScanInputs(length, c);
  const torch::Tensor weight = torch::randn_like(base.x);
  auto step = [&](bool fused) {
    std::vector<torch::Tensor> t = {base.x, base.dt, base.A, base.Bm, base.Cm, base.D};
    for (torch::Tensor& leaf : t) leaf = leaf.clone().requires_grad_(true);
    const torch::Tensor y = fused ? SsdScanFused(t[0], t[1], t[2], t[3], t[4], t[5])
                                  : SsdScanChunked(t[0], t[1], t[2], t[3], t[4], t[5], c.chunk_size);
    (y * weight).sum().backward();
    return t[0].grad();
  };
  torch::Tensor dx_chunked, dx_fused;
  const double chunked_ms = MedianMs([&] { dx_chunked = step(false); }, ctx.repeats);
  const double fused_ms = MedianMs([&] { dx_fused = step(true); }, ctx.repeats);
  PrintPathsRecord("mamba2_scan_training", length, c, fused_ms, chunked_ms, "dx_max_abs_diff",
                   MaxAbsDiff(dx_fused, dx_chunked));
}

void BenchBlock(const BenchContext& ctx, int64_t length, ScanPath path, const char* scan_name) {
  Mamba2Config c;
  c.scan = path;
  Mamba2 block(kDModel, c);
  block->to(ctx.device, ctx.dtype);
  block->eval();
  const torch::Tensor x = torch::randn({kBatch, length, kDModel}).to(ctx.device, ctx.dtype);
  const double block_ms = DeviceMedianMs(ctx, [&] { block(x); }, ctx.repeats);
  Record("mamba2_block")
      .Add("L", length)
      .Add("d_model", kDModel)
      .Add("batch", kBatch)
      .Add("device", ctx.device.str())
      .Add("dtype", ctx.dtype_name())
      .Add("block_ms", block_ms)
      .Add("scan", scan_name)
      .Print();
}

}  // namespace

void RunMamba2Suite(const BenchContext& ctx) {
  torch::manual_seed(0);
  if (ctx.device.is_cpu()) BenchScanTraining(ctx, 2500, Mamba2Config{});
  c10::InferenceMode inference;
  std::vector<int64_t> lengths = {2500};
  if (!ctx.quick) lengths.push_back(kLongLength);
  for (int64_t length : lengths) {
    BenchScan(ctx, length, Mamba2Config{});
    if (ctx.device.is_cpu()) BenchBlock(ctx, length, ScanPath::kFused, "fused");
    BenchBlock(ctx, length, ScanPath::kChunked, "chunked");
  }
}

}  // namespace mambabev::bench
