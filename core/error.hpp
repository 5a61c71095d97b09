#pragma once
// The one exception type for everything a user can get wrong, and how the command reports it.

#include <stdexcept>
#include <string>

namespace airtrack {

/// What went wrong, which decides the exit code (STYLE.md, "Errors").
enum class ErrorKind {
  kUsage,    ///< bad command-line argument: exit 2
  kConfig,   ///< bad config file, key, type or value: exit 2
  kInput,    ///< bad or missing data file: exit 1
  kRuntime,  ///< a failure while running (I/O, numerics): exit 1
};

/// A user-facing error. The message is one line that names the file, the field and the value,
/// e.g. `groundtruth.json: samples/abc/entities/17/bb: expected 4 numbers, got 3`.
class Error : public std::runtime_error {
 public:
  Error(ErrorKind kind, const std::string& message) : std::runtime_error(message), kind_(kind) {}
  ErrorKind kind() const { return kind_; }
  /// 2 for usage and config errors, 1 otherwise.
  int exit_code() const {
    return kind_ == ErrorKind::kUsage || kind_ == ErrorKind::kConfig ? 2 : 1;
  }

 private:
  ErrorKind kind_;
};

[[noreturn]] inline void usage_error(const std::string& m) { throw Error(ErrorKind::kUsage, m); }
[[noreturn]] inline void config_error(const std::string& m) { throw Error(ErrorKind::kConfig, m); }
[[noreturn]] inline void input_error(const std::string& m) { throw Error(ErrorKind::kInput, m); }
[[noreturn]] inline void runtime_error(const std::string& m) {
  throw Error(ErrorKind::kRuntime, m);
}

}  // namespace airtrack
