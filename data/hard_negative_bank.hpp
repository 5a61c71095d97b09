#pragma once
// The bank of mined detections: the hard negatives (false positives) of paper IV that detector
// training samples for a quarter of its later batches, and the
// true and false positives of `airtrack mine` reruns that the secondary classifier (paper III-D)
// trains on. Shared by detector training, `airtrack mine` and `airtrack train classify`.
//
// File format (little-endian), append-only so that a crash never loses a written record:
//   header  : 8 bytes magic "ATHNBANK", u32 version (kVersion)
//   records : u32 payload length n, u32 CRC-32 (IEEE) of the length bytes and the payload,
//             n bytes payload, whose first byte is its kind:
//     0 detection : str flight id, i32 frame, f64 x_left, y_top, w, h, f32 score, i64 step,
//                   u8 label, u8 object class, f32 range_m, str source, str image,
//                   str prev_image, 9 x f64 prev_to_cur (row-major)
//     1 frame mark: str source, str flight id, i32 frame
//   (str = u32 length + bytes.) A frame mark says that `source` has mined that frame
//   completely, so a killed `mine` rerun resumes after it; it is written in the same append as
//   the frame's detections.
// A new file is written atomically (core/fs.hpp), so the header is never torn. On open, records
// are read up to the first torn or corrupt one (short, or CRC mismatch) and the file is
// truncated there, with a warning naming the file and the bytes dropped. A version-1 file (the
// detection fields up to `step`, no kind byte) is rewritten as version 2 on open, atomically.

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

#include "core/types.hpp"
#include "data/dataset.hpp"

namespace airtrack::data {

/// What a mined detection turned out to be against the ground truth (AOT extended IoU,
/// eval/match.hpp).
enum class MinedLabel : std::uint8_t {
  kFalsePositive = 0,  ///< eIoU under fp_iou with every object of its frame
  kTruePositive = 1,   ///< matched an object
};

/// "false_positive", "true_positive".
const char* mined_label_name(MinedLabel label);

/// One detection in the bank. Enough to cut its crop again: the images of frame t and t-1 and
/// the alignment of t-1 onto t that the detector saw.
struct MinedDetection {
  std::string flight_id;
  int frame = 0;          ///< index into Flight::frames
  Box box;                ///< box: x_left, y_top, w, h, frame pixels
  float score = 0;        ///< detector score
  std::int64_t step = 0;  ///< the training step that found it; -1 for `airtrack mine`
  MinedLabel label = MinedLabel::kFalsePositive;
  std::uint8_t object_class = 0;  ///< data::ObjectClass of the matched object (true positives)
  float range_m = std::numeric_limits<float>::quiet_NaN();  ///< the matched object's range
  /// The model that produced it: "train detect" for training-time mining, else the checkpoint
  /// names with their CRC-32 (jobs/mine.hpp).
  std::string source;
  std::string image, prev_image;  ///< absolute paths of frame t and t-1 ("" when not recorded)
  /// Homography from frame t-1 to frame t pixels (row-major 3x3), identity when unaligned.
  std::array<double, 9> prev_to_cur = {1, 0, 0, 0, 1, 0, 0, 0, 1};

  bool operator==(const MinedDetection& o) const;
};

/// The entry of detection `det` on frame `cur` of `flight` (indices into Flight::frames), whose
/// frame t-1 `prev` is aligned onto it by `prev_to_cur`: both images' absolute paths, so the
/// crops can be cut again. A false positive; the caller sets the label, class and range of a
/// true positive.
MinedDetection mined_detection(const Flight& flight, int prev, int cur, const Detection& det,
                               const cv::Matx33d& prev_to_cur, std::int64_t step,
                               const std::string& source);

/// The entries of the bank file `file`: opened (an exclusive flock), copied and closed, so that
/// `mine` may append while a trainer reads them. An input Error when there is no such file
/// (opening would create an empty bank).
std::vector<MinedDetection> read_bank(const std::filesystem::path& file);

/// Marks frame `frame` of `flight_id` as completely mined by `source`.
struct FrameMark {
  std::string source, flight_id;
  int frame = 0;
};

/// CRC-32 (IEEE 802.3, reflected, polynomial 0xEDB88320) of `size` bytes; crc32("123456789")
/// is 0xCBF43926. `crc` continues an earlier sum (0 to start).
std::uint32_t crc32(const void* data, std::size_t size, std::uint32_t crc = 0);

/// The bank: entries in the order they were added, mirrored by the file, and the set of frame
/// marks. One process at a time may open a file (an exclusive flock; a second open is a runtime
/// error). Thread safety: every member function locks one mutex, so add/truncate/size/snapshot may
/// be called from several threads; the references returned by operator[] and entries() stay valid
/// only until the next add or truncate, so a thread reading while another adds uses snapshot().
class HardNegativeBank {
 public:
  static constexpr std::uint32_t kVersion = 2;

  /// Opens `file`, creating it (and its folder) when missing. An input error naming the file
  /// for a wrong magic or version, or a CRC-valid record that does not decode; a torn or corrupt
  /// tail is truncated away with a warning; a version-1 file is upgraded.
  explicit HardNegativeBank(std::filesystem::path file);
  ~HardNegativeBank();
  HardNegativeBank(const HardNegativeBank&) = delete;
  HardNegativeBank& operator=(const HardNegativeBank&) = delete;

  /// Appends the entries that are not duplicates, and then the marks, in one write flushed to
  /// disk (fsync) before returning. A duplicate has the same flight and frame as an entry
  /// already in the bank (or earlier in `entries`) and IoU >= 0.5 with its box, boxes under
  /// 100 px^2 grown to 100 px^2 first (centre and aspect kept, as the AOT extended IoU; a box
  /// with a zero side becomes a 10 x 10 square), whatever its label or source. Returns how many
  /// entries were added.
  std::size_t add(const std::vector<MinedDetection>& entries,
                  const std::vector<FrameMark>& marks = {});

  /// Whether `source` has marked that frame as mined.
  bool is_marked(const std::string& source, const std::string& flight_id, int frame) const;
  /// Frame marks in the bank, all sources.
  std::size_t marks() const;

  /// Keeps the first `count` entries (and the marks written before the next one), in memory
  /// and on disk (durably): a resumed training run
  /// rewinds the bank to its checkpoint's size so that it replays exactly. An input error when
  /// the bank holds fewer than `count`.
  void truncate(std::size_t count);

  std::size_t size() const;
  /// Bounds-checked (std::out_of_range).
  const MinedDetection& operator[](std::size_t i) const;
  const std::vector<MinedDetection>& entries() const;
  /// A copy of the entries, taken under the lock.
  std::vector<MinedDetection> snapshot() const;
  const std::filesystem::path& file() const { return file_; }

 private:
  bool is_duplicate(const MinedDetection& e) const;
  void index(std::size_t i);
  void reindex();
  /// Parses the file's bytes (records from `pos`) into entries_ and marks_; returns the end
  /// of the last good record.
  std::size_t parse(const std::string& bytes, std::uint32_t version);
  void open_locked();
  void write_all(const std::string& bytes) const;
  void sync(const char* what) const;

  std::filesystem::path file_;
  int fd_ = -1;
  mutable std::mutex mutex_;
  std::vector<MinedDetection> entries_;
  std::vector<std::uint64_t> offsets_;  ///< file offset of each entry's record
  /// (source, flight, frame) -> file offset of the mark's record.
  std::map<std::tuple<std::string, std::string, int>, std::uint64_t> marks_;
  std::uint64_t end_ = 0;  ///< file size
  /// (flight, frame) -> indices into entries_, for the duplicate test.
  std::map<std::pair<std::string, int>, std::vector<std::size_t>> by_frame_;
};

}  // namespace airtrack::data
