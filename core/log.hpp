#pragma once
// Logging through spdlog: one default logger to stderr, optionally teed to a file in a run folder.

#include <filesystem>
#include <string>

#include <spdlog/spdlog.h>

namespace airtrack {

/// Sets up the default logger at `level` (trace, debug, info, warn, error, off); a usage Error
/// names an unknown level.
void init_logging(const std::string& level);

/// Also writes the log to `file` (e.g. `<run>/log.txt`), appending.
void add_log_file(const std::filesystem::path& file);

}  // namespace airtrack
