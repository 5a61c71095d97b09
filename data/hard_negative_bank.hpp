#pragma once
// The hard-negative (false-positive) bank of paper IV: detector outputs scoring over 0.2 that
// match no object are saved and sampled for the hard-negative quarter of later batches
// (DESIGN.md section 4, "Training"). Shared by detector training and `airtrack mine`.
//
// File format (little-endian), append-only so that a crash never loses a written entry:
//   header  : 8 bytes magic "ATHNBANK", u32 version (kVersion)
//   records : u32 payload length n, u32 CRC-32 (IEEE) of the length bytes and the payload,
//             n bytes payload = u32 flight id length, flight id bytes, i32 frame,
//             f64 x_left, y_top, w, h, f32 score, i64 step
// One record per entry. A new file is written atomically (core/fs.hpp), so the header is never
// torn. On open, records are read up to the first torn or corrupt one (short, or CRC mismatch)
// and the file is truncated there, with a warning naming the file and the bytes dropped.

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "core/types.hpp"

namespace airtrack::data {

struct HardNegative {
  std::string flight_id;
  int frame = 0;          ///< index into Flight::frames
  Box box;                ///< box: x_left, y_top, w, h, frame pixels
  float score = 0;        ///< detector score
  std::int64_t step = 0;  ///< training step that found it

  bool operator==(const HardNegative& o) const {
    return flight_id == o.flight_id && frame == o.frame && box == o.box && score == o.score &&
           step == o.step;
  }
};

/// CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320) of `size` bytes; crc32("123456789")
/// is 0xCBF43926. `crc` continues an earlier sum (0 to start).
std::uint32_t crc32(const void* data, std::size_t size, std::uint32_t crc = 0);

/// The bank: entries in the order they were added, mirrored by the file. One process at a time
/// may open a file (an exclusive flock; a second open is a runtime error). Thread safety: every
/// member function locks one mutex, so add/truncate/size/snapshot may be called from several
/// threads; the references returned by operator[] and entries() stay valid only until the next
/// add or truncate, so a thread reading while another adds uses snapshot().
class HardNegativeBank {
 public:
  static constexpr std::uint32_t kVersion = 1;

  /// Opens `file`, creating it (and its folder) when missing. An input error naming the file
  /// for a wrong magic or version, or a CRC-valid record that does not decode; a torn or corrupt
  /// tail is truncated away with a warning.
  explicit HardNegativeBank(std::filesystem::path file);
  ~HardNegativeBank();
  HardNegativeBank(const HardNegativeBank&) = delete;
  HardNegativeBank& operator=(const HardNegativeBank&) = delete;

  /// Appends the entries that are not duplicates, then flushes them to disk (fsync) before
  /// returning. A duplicate has the same flight and frame as an entry already in the bank (or
  /// earlier in `entries`) and IoU >= 0.5 with its box. Returns how many were added.
  std::size_t add(const std::vector<HardNegative>& entries);

  /// Keeps the first `count` entries, in memory and on disk (durably): a resumed training run
  /// rewinds the bank to its checkpoint's size so that it replays exactly. An input error when
  /// the bank holds fewer than `count`.
  void truncate(std::size_t count);

  std::size_t size() const;
  /// Bounds-checked (std::out_of_range).
  const HardNegative& operator[](std::size_t i) const;
  const std::vector<HardNegative>& entries() const;
  /// A copy of the entries, taken under the lock.
  std::vector<HardNegative> snapshot() const;
  const std::filesystem::path& file() const { return file_; }

 private:
  bool is_duplicate(const HardNegative& e) const;
  void index(std::size_t i);
  void reindex();
  void write_all(const std::string& bytes) const;
  void sync(const char* what) const;

  std::filesystem::path file_;
  int fd_ = -1;
  mutable std::mutex mutex_;
  std::vector<HardNegative> entries_;
  std::vector<std::uint64_t> offsets_;  ///< file offset of each entry's record
  std::uint64_t end_ = 0;               ///< file size
  /// (flight, frame) -> indices into entries_, for the duplicate test.
  std::map<std::pair<std::string, int>, std::vector<std::size_t>> by_frame_;
};

}  // namespace airtrack::data
