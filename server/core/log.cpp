#include "server/core/log.h"

#include <algorithm>
#include <string>
#include <utility>

#include <spdlog/logger.h>
#include <spdlog/pattern_formatter.h>
#include <spdlog/sinks/stdout_sinks.h>

#include "absl/base/thread_annotations.h"
#include "absl/synchronization/mutex.h"

namespace mambabev::server {
namespace {

// spdlog writes the time (UTC, microseconds); the rest of the line is the event's body.
constexpr char kTextPattern[] = "%Y-%m-%dT%H:%M:%S.%fZ %v";
constexpr char kJsonPattern[] = "{\"time\":\"%Y-%m-%dT%H:%M:%S.%fZ\",%v}";

struct Settings {
  LogFormat format = LogFormat::kText;
  LogLevel least_level = LogLevel::kInfo;
  std::shared_ptr<spdlog::sinks::sink> sink;  // null: stderr
};

// The logger of the current settings; immutable once published.
struct ActiveLog {
  LogFormat format;
  LogLevel least_level;
  std::shared_ptr<spdlog::logger> logger;
};

std::shared_ptr<const ActiveLog> Build(const Settings& s) {
  // A stderr sink per logger: stdout/stderr sinks share spdlog's one console mutex, so lines of
  // an old and a new logger never interleave either.
  std::shared_ptr<spdlog::sinks::sink> sink =
      s.sink != nullptr ? s.sink : std::make_shared<spdlog::sinks::stderr_sink_mt>();
  auto logger = std::make_shared<spdlog::logger>("mambabev", std::move(sink));
  logger->set_formatter(std::make_unique<spdlog::pattern_formatter>(
      s.format == LogFormat::kJson ? kJsonPattern : kTextPattern, spdlog::pattern_time_type::utc));
  logger->set_level(spdlog::level::trace);  // filtered by least_level before formatting
  logger->flush_on(spdlog::level::trace);
  return std::make_shared<const ActiveLog>(ActiveLog{s.format, s.least_level, std::move(logger)});
}

// The process's settings and their logger. Never destroyed, so that threads still running at
// exit can log.
class LogState {
 public:
  static LogState& Get() {
    static LogState* const state = new LogState();
    return *state;
  }

  std::shared_ptr<const ActiveLog> active() const {
    absl::MutexLock lock(&mu_);
    return active_;
  }

  template <typename Change>
  void Update(Change change) {
    absl::MutexLock lock(&mu_);
    change(settings_);
    active_ = Build(settings_);
  }

 private:
  LogState() : active_(Build(settings_)) {}

  mutable absl::Mutex mu_;
  Settings settings_ ABSL_GUARDED_BY(mu_);
  std::shared_ptr<const ActiveLog> active_ ABSL_GUARDED_BY(mu_);
};

spdlog::level::level_enum SpdlogLevel(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug: return spdlog::level::debug;
    case LogLevel::kInfo: return spdlog::level::info;
    case LogLevel::kWarn: return spdlog::level::warn;
    case LogLevel::kError: return spdlog::level::err;
  }
  return spdlog::level::err;
}

// JSON text of `value`, invalid UTF-8 replaced rather than thrown on.
std::string Dump(const LogFields& value) {
  return value.dump(-1, ' ', false, nlohmann::ordered_json::error_handler_t::replace);
}

// "level":"...","event":"...",<fields>: the object without its braces (the pattern adds them
// around the time).
std::string JsonBody(LogLevel level, std::string_view event, const LogFields& fields) {
  LogFields line = {{"level", ToString(level)}, {"event", std::string(event)}};
  if (fields.is_object()) {
    for (const auto& field : fields.items()) line[field.key()] = field.value();
  }
  const std::string object = Dump(line);
  return object.substr(1, object.size() - 2);
}

// A string needs no quotes when it is printable ASCII without spaces, quotes, '=' or '\'.
bool IsBareWord(const std::string& s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](char c) {
    return c > ' ' && c < 0x7f && c != '"' && c != '=' && c != '\\';
  });
}

std::string TextValue(const LogFields& value) {
  if (value.is_string() && IsBareWord(value.get_ref<const std::string&>())) {
    return value.get<std::string>();
  }
  return Dump(value);
}

// "<level> <event> key=value ...", the level padded to five characters.
std::string TextBody(LogLevel level, std::string_view event, const LogFields& fields) {
  std::string line = ToString(level);
  line.resize(5, ' ');
  line += ' ';
  line += event;
  if (fields.is_object()) {
    for (const auto& field : fields.items()) {
      line += ' ';
      line += field.key();
      line += '=';
      line += TextValue(field.value());
    }
  }
  return line;
}

}  // namespace

const char* ToString(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug: return "debug";
    case LogLevel::kInfo: return "info";
    case LogLevel::kWarn: return "warn";
    case LogLevel::kError: return "error";
  }
  return "error";
}

const char* ToString(LogFormat format) { return format == LogFormat::kJson ? "json" : "text"; }

std::optional<LogLevel> LogLevelNamed(std::string_view name) {
  for (LogLevel level : {LogLevel::kDebug, LogLevel::kInfo, LogLevel::kWarn, LogLevel::kError}) {
    if (name == ToString(level)) return level;
  }
  return std::nullopt;
}

std::optional<LogFormat> LogFormatNamed(std::string_view name) {
  for (LogFormat format : {LogFormat::kText, LogFormat::kJson}) {
    if (name == ToString(format)) return format;
  }
  return std::nullopt;
}

void ConfigureLog(LogFormat format, LogLevel least_level) {
  LogState::Get().Update([&](Settings& s) {
    s.format = format;
    s.least_level = least_level;
  });
}

bool LogEnabled(LogLevel level) { return level >= LogState::Get().active()->least_level; }

void Log(LogLevel level, std::string_view event, const LogFields& fields) {
  const std::shared_ptr<const ActiveLog> active = LogState::Get().active();
  if (level < active->least_level) return;
  const std::string body = active->format == LogFormat::kJson ? JsonBody(level, event, fields)
                                                              : TextBody(level, event, fields);
  active->logger->log(SpdlogLevel(level), spdlog::string_view_t(body.data(), body.size()));
}

void SetLogSinkForTesting(std::shared_ptr<spdlog::sinks::sink> sink) {
  LogState::Get().Update([&](Settings& s) { s.sink = std::move(sink); });
}

}  // namespace mambabev::server
