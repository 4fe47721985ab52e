#include "scene/json_cursor.h"

#include <cmath>
#include <fstream>
#include <utility>

#include "absl/strings/str_cat.h"
#include "base/status_macros.h"

namespace mambabev {

absl::StatusOr<Json> ParseJsonFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return absl::NotFoundError(absl::StrCat(path, ": cannot open file"));
  }
  Json doc = Json::parse(in, nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded()) {
    // Parse again with exceptions only to obtain the parser's message (position of the error).
    in.clear();
    in.seekg(0);
    try {
      doc = Json::parse(in);
    } catch (const Json::parse_error& e) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": not valid JSON: ", e.what()));
    }
  }
  return doc;
}

JsonCursor::JsonCursor(const Json& value, std::string file, std::string path)
    : value_(&value), file_(std::move(file)), path_(std::move(path)) {}

absl::Status JsonCursor::Error(absl::string_view what) const {
  if (path_.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(file_, ": ", what));
  }
  return absl::InvalidArgumentError(absl::StrCat(file_, ": ", path_, ": ", what));
}

std::string JsonCursor::ChildPath(absl::string_view key) const {
  return path_.empty() ? std::string(key.data(), key.size()) : absl::StrCat(path_, ".", key);
}

absl::Status JsonCursor::ExpectObject() const {
  return value_->is_object() ? absl::OkStatus() : Error("expected an object");
}

absl::Status JsonCursor::ExpectFormat(absl::string_view name, int64_t version) const {
  MAMBABEV_ASSIGN_OR_RETURN(const JsonCursor format, Field("format"));
  MAMBABEV_ASSIGN_OR_RETURN(const std::string got, format.String());
  if (got != name) return format.Error(absl::StrCat("expected \"", name, "\", got \"", got, "\""));
  MAMBABEV_ASSIGN_OR_RETURN(const JsonCursor format_version, Field("format_version"));
  MAMBABEV_ASSIGN_OR_RETURN(const int64_t v, format_version.Integer());
  if (v != version) {
    return format_version.Error(
        absl::StrCat("unsupported version ", v, " (this reader: ", version, ")"));
  }
  return absl::OkStatus();
}

absl::StatusOr<JsonCursor> JsonCursor::Field(absl::string_view key) const {
  if (!value_->is_object()) return Error("expected an object");
  auto it = value_->find(std::string(key.data(), key.size()));
  if (it == value_->end()) {
    return JsonCursor(*value_, file_, ChildPath(key)).Error("missing field");
  }
  return JsonCursor(*it, file_, ChildPath(key));
}

absl::StatusOr<std::optional<JsonCursor>> JsonCursor::OptionalField(absl::string_view key) const {
  if (!value_->is_object()) return Error("expected an object");
  auto it = value_->find(std::string(key.data(), key.size()));
  if (it == value_->end() || it->is_null()) return std::optional<JsonCursor>();
  return std::optional<JsonCursor>(JsonCursor(*it, file_, ChildPath(key)));
}

absl::StatusOr<size_t> JsonCursor::ArraySize(int64_t expected) const {
  if (!value_->is_array()) {
    return expected >= 0 ? Error(absl::StrCat("expected an array of ", expected, " elements"))
                         : Error("expected an array");
  }
  if (expected >= 0 && value_->size() != static_cast<size_t>(expected)) {
    return Error(
        absl::StrCat("expected an array of ", expected, " elements, got ", value_->size()));
  }
  return value_->size();
}

JsonCursor JsonCursor::Element(size_t index) const {
  return JsonCursor((*value_)[index], file_, absl::StrCat(path_, "[", index, "]"));
}

absl::StatusOr<double> JsonCursor::Number() const {
  if (!value_->is_number()) return Error("expected a number");
  const double v = value_->get<double>();
  if (!std::isfinite(v)) return Error("expected a finite number");
  return v;
}

absl::StatusOr<int64_t> JsonCursor::Integer() const {
  if (value_->is_number_integer()) return value_->get<int64_t>();
  if (value_->is_number_float()) {
    const double v = value_->get<double>();
    if (std::isfinite(v) && v == std::floor(v) && std::fabs(v) < 9.0e15) {
      return static_cast<int64_t>(v);
    }
  }
  return Error("expected an integer");
}

absl::StatusOr<std::string> JsonCursor::String() const {
  if (!value_->is_string()) return Error("expected a string");
  return value_->get<std::string>();
}

absl::StatusOr<bool> JsonCursor::Bool() const {
  if (!value_->is_boolean()) return Error("expected true or false");
  return value_->get<bool>();
}

absl::Status JsonCursor::Numbers(size_t n, double* out) const {
  const std::string what = absl::StrCat("expected ", n, " finite numbers");
  if (!value_->is_array() || value_->size() != n) return Error(what);
  for (size_t i = 0; i < n; ++i) {
    const Json& e = (*value_)[i];
    if (!e.is_number()) return Error(what);
    out[i] = e.get<double>();
    if (!std::isfinite(out[i])) return Error(what);
  }
  return absl::OkStatus();
}

absl::StatusOr<double> JsonCursor::NumberField(absl::string_view key) const {
  auto f = Field(key);
  if (!f.ok()) return f.status();
  return f->Number();
}

absl::StatusOr<int64_t> JsonCursor::IntegerField(absl::string_view key) const {
  auto f = Field(key);
  if (!f.ok()) return f.status();
  return f->Integer();
}

absl::StatusOr<std::string> JsonCursor::StringField(absl::string_view key) const {
  auto f = Field(key);
  if (!f.ok()) return f.status();
  return f->String();
}

absl::Status JsonCursor::NumbersField(absl::string_view key, size_t n, double* out) const {
  auto f = Field(key);
  if (!f.ok()) return f.status();
  return f->Numbers(n, out);
}

}  // namespace mambabev
