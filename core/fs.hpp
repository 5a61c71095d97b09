#pragma once
// Files: atomic writes (nothing a user made is ever half-written) and output folders.

#include <filesystem>
#include <string>
#include <string_view>

#include "core/config.hpp"

namespace airtrack {

namespace fs = std::filesystem;

/// Writes `content` to `path` atomically: a temporary file in the same folder, fsync, rename,
/// fsync of the folder. On any failure the previous file (if any) is untouched and the temporary
/// is removed; throws a runtime Error naming the path. `durable = false` skips the fsyncs (for
/// bulk outputs such as generated frames, whose index file is written durably last).
void write_file_atomic(const fs::path& path, std::string_view content, bool durable = true);

/// `write_file_atomic` of `json.dump(indent)` plus a newline.
void write_json_atomic(const fs::path& path, const Json& json, int indent = 2);

/// The whole file; an input Error naming the path if it cannot be read.
std::string read_file(const fs::path& path);

/// Creates `dir` (and parents) for a command's outputs. An existing non-empty folder is a usage
/// error unless `overwrite` is set, in which case its contents are kept and files are replaced
/// one by one as they are rewritten.
///
/// With `command` ("generate", "export", "eval", ...) the folder is also marked unfinished (a
/// durable `.unfinished` file naming the command) until finish_output_dir: a run killed with
/// kill -9 leaves the mark, and a rerun of the same command takes the folder back without
/// `--overwrite` (its stale temporary files removed) and completes it. The file a reader takes
/// for "finished" (groundtruth.json, manifest.json, metrics.json) is always written last, so a
/// killed run never looks finished.
void prepare_output_dir(const fs::path& dir, bool overwrite, const std::string& command = "");
/// Removes the `.unfinished` mark of prepare_output_dir: every output of `dir` is in place.
void finish_output_dir(const fs::path& dir);
/// Whether `dir` holds an unfinished run's mark, and of which command ("" when none).
std::string unfinished_command(const fs::path& dir);

/// Writes `config.resolved.json` into `dir` (every output folder gets one).
void write_resolved_config(const fs::path& dir, const Json& resolved);

}  // namespace airtrack
