#pragma once
// A progress bar for long work: count, rate, ETA and a status text (the current loss or metric).
// On a terminal it redraws one line on stderr; elsewhere (CI logs, pipes) it logs a line every
// 10 % or 30 s instead. Thread-safe: workers may call `advance` concurrently.

#include <chrono>
#include <cstdint>
#include <mutex>
#include <string>

namespace airtrack {

class Progress {
 public:
  /// `total` <= 0 means unknown (no ETA). `unit` names what is counted ("frames", "steps").
  Progress(std::string label, std::int64_t total, std::string unit = "it");
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  void advance(std::int64_t n = 1);
  /// Shown after the rate, e.g. "loss 0.4213".
  void set_status(std::string status);
  /// Draws the final state and ends the line; called by the destructor if not before.
  void finish();

  std::int64_t done() const { return done_; }
  /// Items per second since construction.
  double rate() const;

  /// "1:02:03" or "02:03".
  static std::string format_duration(double seconds);

 private:
  void draw(bool final);
  std::string line() const;

  using Clock = std::chrono::steady_clock;
  std::string label_, unit_, status_;
  std::int64_t total_, done_ = 0;
  Clock::time_point start_, last_draw_;
  std::int64_t last_logged_decile_ = 0, last_logged_done_ = -1;
  bool tty_, finished_ = false;
  mutable std::mutex mutex_;
};

}  // namespace airtrack
