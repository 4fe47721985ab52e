// LogCapture: the server log's lines (server/core/log.h) kept in memory for a test. Header-only.
//
// While a LogCapture lives, every line goes to it instead of stderr, in the format and from the
// level it was made with; its destructor sends lines to stderr again, as text from info. One at a
// time per process.
//
// Threading: lines may arrive from any thread; lines() may be called from any thread.
#pragma once

#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <spdlog/sinks/base_sink.h>

#include "server/core/log.h"

namespace mambabev::server::testing {

class LogCapture {
 public:
  explicit LogCapture(LogFormat format = LogFormat::kText,
                      LogLevel least_level = LogLevel::kDebug)
      : sink_(std::make_shared<LineSink>()) {
    SetLogSinkForTesting(sink_);
    ConfigureLog(format, least_level);
  }
  ~LogCapture() {
    ConfigureLog(LogFormat::kText, LogLevel::kInfo);
    SetLogSinkForTesting(nullptr);
  }
  LogCapture(const LogCapture&) = delete;
  LogCapture& operator=(const LogCapture&) = delete;

  // Every line so far, without its newline, in the order written.
  std::vector<std::string> lines() const { return sink_->lines(); }

 private:
  class LineSink : public spdlog::sinks::base_sink<std::mutex> {
   public:
    std::vector<std::string> lines() {
      std::lock_guard<std::mutex> lock(mutex_);
      return lines_;
    }

   protected:
    void sink_it_(const spdlog::details::log_msg& msg) override {
      spdlog::memory_buf_t formatted;
      formatter_->format(msg, formatted);
      std::string line(formatted.data(), formatted.size());
      while (!line.empty() && line.back() == '\n') line.pop_back();
      lines_.push_back(std::move(line));
    }
    void flush_() override {}

   private:
    std::vector<std::string> lines_;  // guarded by mutex_ (base_sink's)
  };

  std::shared_ptr<LineSink> sink_;
};

}  // namespace mambabev::server::testing
