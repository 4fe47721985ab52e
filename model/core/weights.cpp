#include "model/core/weights.h"

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>

#include "base/sha256.h"

namespace mambabev {
namespace {

// ---- Load checks ------------------------------------------------------------------------------

bool IsOptional(const std::string& name, const std::vector<std::string>& optional_names) {
  const size_t dot = name.rfind('.');
  const std::string last = dot == std::string::npos ? name : name.substr(dot + 1);
  return std::find(optional_names.begin(), optional_names.end(), last) != optional_names.end();
}

void AppendList(std::ostringstream& out, const char* label, const std::vector<std::string>& names) {
  for (const std::string& n : names) out << "\n  " << label << ": " << n;
}

}  // namespace

bool LoadReport::ok() const {
  return missing.empty() && unexpected.empty() && shape_mismatches.empty() &&
         dtype_mismatches.empty();
}

std::string LoadReport::ToString() const {
  std::ostringstream out;
  out << source << ": " << loaded.size() << " loaded (" << converted.size() << " converted), "
      << missing.size() << " missing, " << unexpected.size() << " unexpected, "
      << shape_mismatches.size() << " shape mismatches, " << dtype_mismatches.size()
      << " dtype mismatches";
  AppendList(out, "missing", missing);
  AppendList(out, "unexpected", unexpected);
  for (const ShapeMismatch& m : shape_mismatches)
    out << "\n  shape mismatch: " << m.name << ": expected " << ShapeString(m.expected) << ", got "
        << ShapeString(m.got);
  for (const DtypeMismatch& m : dtype_mismatches)
    out << "\n  dtype mismatch: " << m.name << ": expected " << c10::toString(m.expected)
        << ", got " << c10::toString(m.got);
  return out.str();
}

void LoadReport::ThrowIfNotOk() const {
  if (!ok()) throw WeightsError(source, ToString());
}

std::vector<std::pair<std::string, torch::Tensor>> NamedTensors(const torch::nn::Module& module) {
  std::vector<std::pair<std::string, torch::Tensor>> named;
  for (const auto& item : module.named_parameters(/*recurse=*/true))
    if (item.value().defined()) named.emplace_back(item.key(), item.value().detach());
  for (const auto& item : module.named_buffers(/*recurse=*/true))
    if (item.value().defined()) named.emplace_back(item.key(), item.value().detach());
  return named;
}

void SaveModule(const torch::nn::Module& module, const std::string& path,
                const std::map<std::string, std::string>& metadata) {
  std::map<std::string, torch::Tensor> tensors;
  for (auto& [name, tensor] : NamedTensors(module)) tensors.emplace(name, tensor);
  WriteSafetensors(path, tensors, metadata);
}

LoadReport LoadModule(torch::nn::Module& module,
                      const std::map<std::string, torch::Tensor>& tensors,
                      const LoadOptions& options, const std::string& source) {
  LoadReport report;
  report.source = source;
  std::vector<std::pair<torch::Tensor, const torch::Tensor*>> copies;  // (target, file tensor)
  std::set<std::string> seen;
  auto named = NamedTensors(module);
  std::sort(named.begin(), named.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  for (const auto& [name, target] : named) {
    const auto it = tensors.find(name);
    if (it == tensors.end()) {
      (IsOptional(name, options.optional_names) ? report.absent_optional : report.missing)
          .push_back(name);
      continue;
    }
    seen.insert(name);
    const torch::Tensor& src = it->second;
    bool usable = true;
    if (src.sizes() != target.sizes()) {
      report.shape_mismatches.push_back({name, target.sizes().vec(), src.sizes().vec()});
      usable = false;
    }
    const bool convertible =
        options.allow_dtype_conversion && src.is_floating_point() && target.is_floating_point();
    if (src.scalar_type() != target.scalar_type() && !convertible) {
      report.dtype_mismatches.push_back({name, target.scalar_type(), src.scalar_type()});
      usable = false;
    }
    if (!usable) continue;
    copies.emplace_back(target, &src);
    report.loaded.push_back(name);
    if (src.scalar_type() != target.scalar_type()) report.converted.push_back(name);
  }
  for (const auto& [name, unused] : tensors)
    if (!seen.count(name)) report.unexpected.push_back(name);

  if (!report.ok() && !options.allow_partial) {
    report.loaded.clear();
    report.converted.clear();
    return report;
  }
  torch::NoGradGuard no_grad;
  for (auto& [target, src] : copies) target.copy_(*src);
  return report;
}

LoadReport LoadModule(torch::nn::Module& module, const std::string& path,
                      const LoadOptions& options) {
  return LoadModule(module, ReadSafetensors(path), options, path);
}

std::string FileSha256(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw WeightsError(path, std::string("cannot open: ") + std::strerror(errno));
  Sha256 sha;
  std::vector<char> chunk(1 << 20);
  while (in) {
    in.read(chunk.data(), static_cast<std::streamsize>(chunk.size()));
    sha.Update(std::string_view(chunk.data(), static_cast<size_t>(in.gcount())));
  }
  if (in.bad()) throw WeightsError(path, "read failed while hashing");
  return sha.HexDigest();
}

}  // namespace mambabev
