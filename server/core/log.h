// The server's log: one line per event on stderr, as text or as JSON (docs/operations.md, "Logs").
//
// An event is a stable snake_case name (what operators search and alert on) and ordered fields:
//   Log(LogLevel::kError, "model_failure", {{"batch_size", 4}, {"error", status.message()}});
// Text (logfmt-like; a string with spaces, quotes, '=' or non-ASCII is quoted and escaped as a
// JSON string):
//   2026-12-18T10:00:00.123456Z error model_failure batch_size=4 error="CUDA out of memory"
// JSON, one object per line, the fields after time, level and event:
//   {"time":"2026-12-18T10:00:00.123456Z","level":"error","event":"model_failure",
//    "batch_size":4,"error":"CUDA out of memory"}
// Time is UTC with microseconds (RFC 3339). Bytes that are not UTF-8 are written as U+FFFD.
// Fields must not be named time, level or event.
//
// What is logged: never an image, a bearer token, or (at info and above) a session id or tenant.
//
// Threading: every function may be called from any thread at any time; the lines of concurrent
// calls never interleave (spdlog's logger and its stderr sink are thread-safe). Log() writes and
// flushes before it returns, so a line is out before a std::_Exit that follows it.
#pragma once

#include <memory>
#include <optional>
#include <string_view>

#include <nlohmann/json.hpp>

namespace spdlog::sinks {
class sink;
}

namespace mambabev::server {

enum class LogLevel { kDebug, kInfo, kWarn, kError };
enum class LogFormat { kText, kJson };

// An event's fields, in the order given: an object, or null for none.
using LogFields = nlohmann::ordered_json;

// "debug", "info", "warn", "error"; "text", "json".
const char* ToString(LogLevel level);
const char* ToString(LogFormat format);
// The inverse of ToString; nullopt for any other name.
std::optional<LogLevel> LogLevelNamed(std::string_view name);
std::optional<LogFormat> LogFormatNamed(std::string_view name);

// The format and the least level written, for every later line. Until the first call: text, info.
void ConfigureLog(LogFormat format, LogLevel least_level);

// Whether an event at `level` is written (to skip building fields, e.g. for debug events).
bool LogEnabled(LogLevel level);

// Writes one event, when `level` is enabled.
void Log(LogLevel level, std::string_view event, const LogFields& fields = nullptr);

// Every later line goes to `sink` instead of stderr; null: stderr again. For tests.
void SetLogSinkForTesting(std::shared_ptr<spdlog::sinks::sink> sink);

}  // namespace mambabev::server
