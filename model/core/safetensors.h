// Reading and writing the safetensors format (huggingface/safetensors), the weights file format
// of this project (see docs/weights.md):
//
//   8 bytes    N, unsigned little-endian: length of the JSON header
//   N bytes    JSON object {name: {"dtype": "F32", "shape": [..], "data_offsets": [begin, end]}},
//              optional "__metadata__": {string: string}; padded with spaces
//   rest       raw little-endian tensor data, row-major; offsets are relative to its start
//
// Supported dtypes: F32, F16, BF16, F64, I64, I32, I16, I8, U8, BOOL. Threading: free functions
// without shared state; safe to call concurrently on different files.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>

namespace mambabev {

// Any failure to read, write, validate or load weights. what() starts with the file path (or
// another source name) and names the tensor and the problem:
//   "w.safetensors: tensor 'conv.weight': data_offsets [0, 12] hold 12 bytes, but F32 [2, 2]
//    needs 16".
class WeightsError : public std::runtime_error {
 public:
  WeightsError(const std::string& source, const std::string& detail)
      : std::runtime_error(source + ": " + detail) {}
};

// Largest header accepted on read (the reference implementation's limit).
inline constexpr uint64_t kMaxSafetensorsHeaderBytes = 100'000'000;

// Reads every tensor of the file into CPU tensors of the stored dtype and shape. When `metadata`
// is given it receives the "__metadata__" map (cleared first). The whole file is validated before
// data is read: header length within bounds and the file; header strict JSON (ParseStrictJson:
// no duplicate keys, nesting below 256 levels) and an object; each entry has
// exactly dtype, shape and data_offsets; known dtype; begin <= end; end - begin ==
// numel * itemsize; data regions cover the data section exactly, contiguous and without overlap;
// BOOL bytes are 0 or 1. Throws WeightsError naming the path and the offending tensor (entries
// are checked in name order).
std::map<std::string, torch::Tensor> ReadSafetensors(
    const std::string& path, std::map<std::string, std::string>* metadata = nullptr);

// Writes tensors (copied to CPU and made contiguous; values and dtypes unchanged) and metadata.
// Header: "__metadata__" (when not empty) then tensor entries sorted by name, padded with spaces
// to a multiple of 8 bytes. Data: ordered by descending dtype alignment, then name, as the
// reference writer does, so every tensor starts aligned to its item size. Writes to
// `path` + ".tmp" and renames, so readers never see a partial file. Throws WeightsError for an
// unsupported dtype, an empty or "__metadata__" name, a name or metadata string that is not
// valid UTF-8, or an I/O failure.
void WriteSafetensors(const std::string& path, const std::map<std::string, torch::Tensor>& tensors,
                      const std::map<std::string, std::string>& metadata = {});

// A shape as the error messages here and in weights.h write it: "[2, 2]", "[]" for a scalar.
std::string ShapeString(c10::IntArrayRef shape);

}  // namespace mambabev
