#include "core/progress.hpp"

#include <unistd.h>

#include <cstdio>

#include <spdlog/spdlog.h>

namespace airtrack {

Progress::Progress(std::string label, std::int64_t total, std::string unit)
    : label_(std::move(label)),
      unit_(std::move(unit)),
      total_(total),
      start_(Clock::now()),
      last_draw_(start_),
      tty_(::isatty(STDERR_FILENO) == 1) {}

Progress::~Progress() { finish(); }

void Progress::advance(std::int64_t n) {
  std::lock_guard<std::mutex> lock(mutex_);
  done_ += n;
  draw(false);
}

void Progress::set_status(std::string status) {
  std::lock_guard<std::mutex> lock(mutex_);
  status_ = std::move(status);
}

void Progress::finish() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (finished_) return;
  finished_ = true;
  draw(true);
}

double Progress::rate() const {
  const double s = std::chrono::duration<double>(Clock::now() - start_).count();
  return s > 0 ? double(done_) / s : 0.0;
}

std::string Progress::format_duration(double seconds) {
  if (!(seconds >= 0) || seconds > 360000) return "--:--";
  const long t = long(seconds + 0.5);
  char buf[32];
  if (t >= 3600)
    std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", t / 3600, t / 60 % 60, t % 60);
  else
    std::snprintf(buf, sizeof buf, "%02ld:%02ld", t / 60, t % 60);
  return buf;
}

std::string Progress::line() const {
  const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
  const double r = elapsed > 0 ? double(done_) / elapsed : 0.0;
  char buf[256];
  std::string s = label_;
  if (total_ > 0) {
    const double f = std::min(1.0, double(done_) / double(total_));
    constexpr int kWidth = 24;
    const int filled = int(f * kWidth);
    s += " [" + std::string(filled, '#') + std::string(kWidth - filled, '.') + "]";
    std::snprintf(buf, sizeof buf, " %lld/%lld %s %3.0f%%", (long long)done_, (long long)total_,
                  unit_.c_str(), 100 * f);
  } else {
    std::snprintf(buf, sizeof buf, " %lld %s", (long long)done_, unit_.c_str());
  }
  s += buf;
  std::snprintf(buf, sizeof buf, " | %.3g %s/s | %s", r, unit_.c_str(),
                format_duration(elapsed).c_str());
  s += buf;
  if (total_ > 0 && done_ < total_ && r > 0)
    s += " ETA " + format_duration(double(total_ - done_) / r);
  if (!status_.empty()) s += " | " + status_;
  return s;
}

void Progress::draw(bool final) {
  const auto now = Clock::now();
  if (tty_) {
    if (!final && now - last_draw_ < std::chrono::milliseconds(100)) return;
    last_draw_ = now;
    std::fprintf(stderr, "\r\033[K%s%s", line().c_str(), final ? "\n" : "");
    std::fflush(stderr);
    return;
  }
  // Not a terminal: a log line at each new decile or after 30 s of silence, and at the end.
  const std::int64_t decile = total_ > 0 ? done_ * 10 / total_ : 0;
  const bool changed = done_ != last_logged_done_;
  if ((final && changed) || decile > last_logged_decile_ ||
      (changed && now - last_draw_ > std::chrono::seconds(30))) {
    last_logged_decile_ = decile;
    last_logged_done_ = done_;
    last_draw_ = now;
    spdlog::info("{}", line());
  }
}

}  // namespace airtrack
