// JsonCursor: typed, validating access to one value inside a parsed JSON document, with errors
// that name the file and the field, e.g.
//   "scenes/a/scene.json: frames[3].cameras[2].intrinsics: expected 3x3 numbers".
//
// Every accessor checks the JSON type (and finiteness for numbers) and returns
// absl::InvalidArgumentError naming "<file>: <path>" on mismatch. A cursor borrows the document:
// the Json value must outlive it. Threading: plain value type.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mambabev {

// Insertion-ordered JSON: key order of a file is kept (the nuScenes devkit's tie-breaking among
// equal scores depends on the order of the submission's samples).
using Json = nlohmann::ordered_json;

// Parses a JSON file. NotFound if it cannot be opened, InvalidArgument (naming the file and the
// parser's position) if it is not valid JSON.
absl::StatusOr<Json> ParseJsonFile(const std::string& path);

class JsonCursor {
 public:
  // `file` prefixes every error; `path` is the field path of `value` ("" for the document root).
  JsonCursor(const Json& value, std::string file, std::string path = "");

  const Json& value() const { return *value_; }
  const std::string& path() const { return path_; }

  // "<file>: <path>: <what>" as InvalidArgument (the path part is left out at the root).
  absl::Status Error(absl::string_view what) const;

  // A required member of an object: error "missing field" when absent, "expected an object" when
  // this is not an object. A member holding null counts as present.
  absl::StatusOr<JsonCursor> Field(absl::string_view key) const;
  // An optional member: nullopt when absent or null. Error when this is not an object.
  absl::StatusOr<std::optional<JsonCursor>> OptionalField(absl::string_view key) const;

  // Array access. ArraySize fails unless this is an array (of exactly `expected` elements when
  // expected >= 0).
  absl::StatusOr<size_t> ArraySize(int64_t expected = -1) const;
  JsonCursor Element(size_t index) const;  // precondition: array with index < size

  absl::Status ExpectObject() const;
  absl::StatusOr<double> Number() const;    // finite number
  absl::StatusOr<int64_t> Integer() const;  // integral number
  absl::StatusOr<std::string> String() const;
  absl::StatusOr<bool> Bool() const;
  // Exactly `n` finite numbers into out[0..n).
  absl::Status Numbers(size_t n, double* out) const;

  // Member shorthands: Field(key) then the typed accessor.
  absl::StatusOr<double> NumberField(absl::string_view key) const;
  absl::StatusOr<int64_t> IntegerField(absl::string_view key) const;
  absl::StatusOr<std::string> StringField(absl::string_view key) const;
  absl::Status NumbersField(absl::string_view key, size_t n, double* out) const;

  // The header every versioned file of the project starts with: "format" must be `name` and
  // "format_version" must be `version` (errors name what was found, and this reader's version).
  absl::Status ExpectFormat(absl::string_view name, int64_t version) const;

 private:
  std::string ChildPath(absl::string_view key) const;

  const Json* value_;
  std::string file_;
  std::string path_;
};

}  // namespace mambabev
