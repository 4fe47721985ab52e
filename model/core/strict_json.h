// Strict JSON reading on nlohmann-json, for the model's config files and safetensors headers.
//
//   nlohmann::ordered_json config = ParseStrictJson<nlohmann::ordered_json>(text);
//   nlohmann::json header = ParseStrictJson(text);  // std::map objects: O(log n) per key
//
// Accepts exactly RFC 8259 JSON: nlohmann's parser without comments already refuses trailing
// commas, NaN/Infinity, invalid UTF-8 and lone surrogates; this adds what nlohmann lets through:
// duplicate object keys (nlohmann keeps the last), a leading byte order mark, nesting of
// kMaxJsonDepth levels or more (input a safetensors file may bring from anywhere). A number
// literal that fits int64 is an integer (is_number_integer(), get<int64_t>() exact); every other
// number, including an integer beyond int64 that nlohmann would keep as uint64, is a double.
//
// Errors throw JsonParseError, "line L, column C: <what>" with the 1-based line and column (in
// bytes) of the offending byte: "line 3, column 1: syntax error while parsing object key -
// unexpected '}'; expected string literal", "line 1, column 10: duplicate key \"a\"".
// Threading: free functions without shared state.
#pragma once

#include <nlohmann/json.hpp>

#include <cstddef>
#include <cstdint>
#include <iterator>
#include <limits>
#include <stdexcept>
#include <string>
#include <string_view>
#include <unordered_set>
#include <vector>

namespace mambabev {

class JsonParseError : public std::runtime_error {
 public:
  JsonParseError(int64_t line, int64_t column, const std::string& detail)
      : std::runtime_error("line " + std::to_string(line) + ", column " + std::to_string(column) +
                           ": " + detail),
        line_(line),
        column_(column) {}
  int64_t line() const { return line_; }
  int64_t column() const { return column_; }

 private:
  int64_t line_;
  int64_t column_;
};

// Objects and arrays may nest this deep at most minus one (the document itself is depth 0).
inline constexpr int kMaxJsonDepth = 256;

// "null", "bool", "integer", "number" (a double), "string", "array", "object"; what error
// messages call a value's type ("expected integer, got number").
template <typename Json>
const char* JsonTypeName(const Json& v) {
  if (v.is_null()) return "null";
  if (v.is_boolean()) return "bool";
  if (v.is_number_integer()) return "integer";
  if (v.is_number()) return "number";
  if (v.is_string()) return "string";
  if (v.is_array()) return "array";
  if (v.is_object()) return "object";
  return "binary";
}

namespace strict_json_internal {

// A char iterator that records how far nlohmann's lexer has read (it reads byte by byte), so
// the callback knows where a key or a container starts.
class TrackingIterator {
 public:
  using iterator_category = std::input_iterator_tag;
  using value_type = char;
  using difference_type = std::ptrdiff_t;
  using pointer = const char*;
  using reference = const char&;

  TrackingIterator(const char* p, const char** read_to) : p_(p), read_to_(read_to) {}
  reference operator*() const { return *p_; }
  TrackingIterator& operator++() {
    *read_to_ = ++p_;
    return *this;
  }
  TrackingIterator operator++(int) {
    TrackingIterator before = *this;
    ++*this;
    return before;
  }
  bool operator==(const TrackingIterator& other) const { return p_ == other.p_; }
  bool operator!=(const TrackingIterator& other) const { return p_ != other.p_; }

 private:
  const char* p_;
  const char** read_to_;
};

// Bytes outside printable ASCII as \xNN, so a message never carries broken UTF-8.
inline std::string Printable(std::string_view s) {
  static const char kHex[] = "0123456789abcdef";
  std::string out;
  for (unsigned char c : s) {
    if (c >= 0x20 && c < 0x7f) {
      out += static_cast<char>(c);
    } else {
      out += "\\x";
      out += kHex[c >> 4];
      out += kHex[c & 0xf];
    }
  }
  return out;
}

[[noreturn]] inline void FailAt(std::string_view text, size_t at, const std::string& detail) {
  int64_t line = 1, column = 1;
  for (size_t i = 0; i < at && i < text.size(); ++i) {
    if (text[i] == '\n') {
      ++line;
      column = 1;
    } else {
      ++column;
    }
  }
  throw JsonParseError(line, column, Printable(detail));
}

// nlohmann's what() without its "[json.exception.parse_error.101] parse error at line 1,
// column 2: " prefix (its column is off after a number; FailAt counts again).
inline std::string Detail(const char* what) {
  const std::string_view w(what);
  size_t from = w.find("parse error");
  from = from == std::string_view::npos ? w.find("] ") : w.find(": ", from);
  return std::string(from == std::string_view::npos ? w : w.substr(from + 2));
}

// Index of the opening quote of the string whose closing quote is at `close`.
inline size_t StringStart(std::string_view text, size_t close) {
  for (size_t j = close; j-- > 0;) {
    if (text[j] != '"') continue;
    size_t backslashes = 0;
    while (backslashes < j && text[j - 1 - backslashes] == '\\') ++backslashes;
    if (backslashes % 2 == 0) return j;
  }
  return close;
}

}  // namespace strict_json_internal

// Parses one JSON document as described at the top. Json: nlohmann::json or ordered_json.
template <typename Json = nlohmann::json>
Json ParseStrictJson(std::string_view text) {
  namespace in = strict_json_internal;
  using Event = nlohmann::json::parse_event_t;
  if (text.substr(0, 3) == "\xEF\xBB\xBF")
    in::FailAt(text, 0, "unexpected byte order mark; expected a value");
  const char* read_to = text.data();
  std::vector<std::unordered_set<std::string>> keys;  // one set per open object
  const typename Json::parser_callback_t callback = [&](int depth, Event event, Json& parsed) {
    const size_t read = static_cast<size_t>(read_to - text.data());
    switch (event) {
      case Event::object_start:
      case Event::array_start:
      case Event::value:
        if (depth >= kMaxJsonDepth)
          in::FailAt(text, read - 1,
                     "nesting depth must be below " + std::to_string(kMaxJsonDepth));
        if (event == Event::object_start) keys.emplace_back();
        if (parsed.is_number_unsigned() &&
            parsed.template get<uint64_t>() >
                static_cast<uint64_t>(std::numeric_limits<int64_t>::max()))
          parsed = static_cast<double>(parsed.template get<uint64_t>());
        break;
      case Event::key: {
        const std::string& key = parsed.template get_ref<const std::string&>();
        // The lexer stopped right after the key's closing quote.
        if (!keys.back().insert(key).second)
          in::FailAt(text, in::StringStart(text, read - 1), "duplicate key \"" + key + "\"");
        break;
      }
      case Event::object_end:
        keys.pop_back();
        break;
      case Event::array_end:
        break;
    }
    return true;
  };
  try {
    return Json::parse(in::TrackingIterator(text.data(), &read_to),
                       in::TrackingIterator(text.data() + text.size(), &read_to), callback,
                       /*allow_exceptions=*/true, /*ignore_comments=*/false);
  } catch (const nlohmann::json::parse_error& e) {
    in::FailAt(text, e.byte > 0 ? e.byte - 1 : 0, in::Detail(e.what()));
  } catch (const nlohmann::json::exception& e) {
    // A number beyond double range (out_of_range.406), reported after the number was read.
    in::FailAt(text, static_cast<size_t>(read_to - text.data()) - 1, in::Detail(e.what()));
  }
}

}  // namespace mambabev
