// Weights of a torch::nn::Module as a safetensors file (see docs/weights.md): every named
// parameter and buffer under its full dotted name ("img_neck.fpn_convs.0.conv.weight").
//
// Loading is strict by default: every name, shape and dtype is checked against the module and
// nothing is copied unless all match, so a failed load leaves the module untouched. The
// LoadReport names every problem; callers decide whether to fail.
//
// Threading: these functions read or write the module's tensors; do not run them while another
// thread uses the module.
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>
#include <vector>

#include "model/core/safetensors.h"

namespace mambabev {

struct LoadOptions {
  // false (default): strict; nothing is copied unless the report is ok().
  // true: every tensor present in both with the right shape (and dtype, or a convertible one) is
  // copied; the report still lists the rest. For loading the shared parts of another model
  // (converted BEVFormer weights into MambaBEV, whose Mamba parts are then missing).
  bool allow_partial = false;
  // true: a floating-point tensor of another floating-point dtype is converted on copy (F16 file
  // into F32 parameters); listed in LoadReport::converted. Integer and bool tensors must always
  // match exactly. false (default): any dtype difference is a mismatch.
  bool allow_dtype_conversion = false;
  // Module tensors whose last name component is listed may be absent from the file: they are
  // listed in LoadReport::absent_optional, not missing, and keep their value. When present they
  // are checked and loaded like any other. Default: BatchNorm's training step counter, which the
  // BEVFormer converter drops and inference never reads.
  std::vector<std::string> optional_names = {"num_batches_tracked"};
};

struct ShapeMismatch {
  std::string name;
  std::vector<int64_t> expected;  // the module's
  std::vector<int64_t> got;       // the file's
};

struct DtypeMismatch {
  std::string name;
  torch::ScalarType expected;  // the module's
  torch::ScalarType got;       // the file's
};

// What a load found. Every list is sorted by name.
struct LoadReport {
  std::string source;                        // the file path, or the caller's name for a tensor map
  std::vector<std::string> loaded;           // copied into the module
  std::vector<std::string> converted;        // the loaded ones whose dtype was converted
  std::vector<std::string> absent_optional;  // optional module tensors not in the file
  std::vector<std::string> missing;          // in the module, not in the file
  std::vector<std::string> unexpected;       // in the file, not in the module
  std::vector<ShapeMismatch> shape_mismatches;
  std::vector<DtypeMismatch> dtype_mismatches;

  // No missing, unexpected, shape- or dtype-mismatched tensor.
  bool ok() const;
  // One summary line ("w.safetensors: 0 loaded, 1 missing, ...") then one line per problem,
  // each naming the tensor: "  shape mismatch: fc.weight: expected [4, 3], got [3, 4]".
  std::string ToString() const;
  // Throws WeightsError(source, ToString()) unless ok().
  void ThrowIfNotOk() const;
};

// Every named parameter and buffer (recursively, defined ones), detached, in the module's order.
std::vector<std::pair<std::string, torch::Tensor>> NamedTensors(const torch::nn::Module& module);

// Writes NamedTensors(module) with WriteSafetensors. Throws WeightsError.
void SaveModule(const torch::nn::Module& module, const std::string& path,
                const std::map<std::string, std::string>& metadata = {});

// Checks `tensors` against the module and copies under NoGradGuard (to the module's device and,
// when allowed, dtype) as LoadOptions say. `source` names the tensors in the report.
LoadReport LoadModule(torch::nn::Module& module,
                      const std::map<std::string, torch::Tensor>& tensors,
                      const LoadOptions& options = {}, const std::string& source = "<tensors>");
// Reads `path` (ReadSafetensors, which throws WeightsError for a bad file) and loads it.
LoadReport LoadModule(torch::nn::Module& module, const std::string& path,
                      const LoadOptions& options = {});

// The identity of a weights file: SHA-256 of its bytes as 64 lowercase hex digits (base/sha256.h,
// OpenSSL). Throws WeightsError when the file cannot be read.
std::string FileSha256(const std::string& path);

}  // namespace mambabev
