#include "core/fs.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "core/error.hpp"

namespace airtrack {
namespace {

std::string errno_text() { return std::strerror(errno); }

// Temporary names are unique per process and call, so concurrent writers never collide.
fs::path temporary_name(const fs::path& path) {
  static std::atomic<unsigned> counter{0};
  return path.parent_path() / ("." + path.filename().string() + ".tmp" +
                               std::to_string(::getpid()) + "-" + std::to_string(counter++));
}

void fsync_dir(const fs::path& dir) {
  const int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd < 0) return;  // best effort: not every filesystem allows it
  ::fsync(fd);
  ::close(fd);
}

}  // namespace

void write_file_atomic(const fs::path& path, std::string_view content, bool durable) {
  const fs::path tmp = temporary_name(path);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) runtime_error(path.string() + ": cannot write: " + errno_text());
  const char* p = content.data();
  std::size_t left = content.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string why = errno_text();
      ::close(fd);
      ::unlink(tmp.c_str());
      runtime_error(path.string() + ": write failed: " + why);
    }
    p += n;
    left -= std::size_t(n);
  }
  if ((durable && ::fsync(fd) != 0) || ::close(fd) != 0) {
    const std::string why = errno_text();
    ::unlink(tmp.c_str());
    runtime_error(path.string() + ": write failed: " + why);
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = errno_text();
    ::unlink(tmp.c_str());
    runtime_error(path.string() + ": cannot replace: " + why);
  }
  if (durable) fsync_dir(path.parent_path());
}

void write_json_atomic(const fs::path& path, const Json& json, int indent) {
  write_file_atomic(path, json.dump(indent) + "\n");
}

std::string read_file(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) input_error(path.string() + ": cannot open: " + errno_text());
  std::ostringstream s;
  s << in.rdbuf();
  if (in.bad()) input_error(path.string() + ": read failed");
  return s.str();
}

namespace {

constexpr const char* kUnfinished = ".unfinished";

/// True for a name temporary_name makes: `.<name>.tmp<digits>-<digits>`, nothing else.
bool is_temporary_name(const std::string& name) {
  const std::size_t tmp = name.rfind(".tmp");
  if (name.size() < 2 || name[0] != '.' || tmp == std::string::npos || tmp < 2) return false;
  const std::size_t dash = name.find('-', tmp);
  auto digits = [&name](std::size_t from, std::size_t to) {
    if (from >= to) return false;
    for (std::size_t i = from; i < to; ++i)
      if (name[i] < '0' || name[i] > '9') return false;
    return true;
  };
  return dash != std::string::npos && digits(tmp + 4, dash) && digits(dash + 1, name.size());
}

/// Temporary files of write_file_atomic left by a killed run (a user's own dot-files stay).
void remove_stale_temporaries(const fs::path& dir) {
  std::error_code ec;
  for (auto it = fs::recursive_directory_iterator(dir, ec);
       !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
    if (is_temporary_name(it->path().filename().string()) && it->is_regular_file(ec))
      fs::remove(it->path(), ec);
  }
}

}  // namespace

std::string unfinished_command(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_regular_file(dir / kUnfinished, ec)) return "";
  std::ifstream in(dir / kUnfinished);
  std::string command;
  std::getline(in, command);
  return command.empty() ? "?" : command;
}

void prepare_output_dir(const fs::path& dir, bool overwrite, const std::string& command) {
  std::error_code ec;
  if (fs::exists(dir, ec)) {
    if (!fs::is_directory(dir, ec)) usage_error(dir.string() + ": exists and is not a folder");
    const std::string left = unfinished_command(dir);
    const bool resume = !command.empty() && left == command;
    if (!overwrite && !resume && !fs::is_empty(dir, ec))
      usage_error(dir.string() + ": folder exists and is not empty" +
                  (left.empty() ? std::string()
                                : " (an unfinished '" + left + "' run; rerun it to complete it)") +
                  " (pass --overwrite)");
    if (resume || overwrite) remove_stale_temporaries(dir);
  } else {
    fs::create_directories(dir, ec);
    if (ec) runtime_error(dir.string() + ": cannot create folder: " + ec.message());
  }
  if (!command.empty()) write_file_atomic(dir / kUnfinished, command + "\n");
}

void finish_output_dir(const fs::path& dir) {
  std::error_code ec;
  fs::remove(dir / kUnfinished, ec);
  if (ec) runtime_error((dir / kUnfinished).string() + ": cannot remove: " + ec.message());
  fsync_dir(dir);
}

void write_resolved_config(const fs::path& dir, const Json& resolved) {
  write_json_atomic(dir / "config.resolved.json", resolved);
}

}  // namespace airtrack
