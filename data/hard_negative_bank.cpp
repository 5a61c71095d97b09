#include "data/hard_negative_bank.hpp"

#include <array>
#include <cerrno>
#include <cmath>
#include <cstring>

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <spdlog/spdlog.h>

#include "core/error.hpp"
#include "core/fs.hpp"

namespace airtrack::data {
namespace {

constexpr char kMagic[8] = {'A', 'T', 'H', 'N', 'B', 'A', 'N', 'K'};
constexpr std::size_t kHeaderSize = sizeof kMagic + 4;
constexpr std::size_t kRecordHeaderSize = 8;  // u32 length, u32 CRC
// Two entries at the same place in the same frame are one detection found twice.
constexpr double kDuplicateIou = 0.5;
// Boxes under this area are grown to it (centre and aspect kept) before the duplicate IoU, as
// the AOT extended IoU grows small boxes: aircraft boxes of a few pixels shifted by one pixel,
// and degenerate boxes of an untrained size head, are still the same detection.
constexpr double kDuplicateMinArea = 100;

Box grown(const Box& b) {
  if (b.area() >= kDuplicateMinArea) return b;
  double w = std::sqrt(kDuplicateMinArea), h = w;  // a zero side: a square
  if (b.w > 0 && b.h > 0) {
    w = std::sqrt(kDuplicateMinArea * b.w / b.h);
    h = kDuplicateMinArea / w;
  }
  return {b.cx() - w / 2, b.cy() - h / 2, w, h};
}

constexpr std::array<std::uint32_t, 256> make_crc_table() {
  std::array<std::uint32_t, 256> t{};
  for (std::uint32_t i = 0; i < 256; ++i) {
    std::uint32_t c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    t[i] = c;
  }
  return t;
}
constexpr std::array<std::uint32_t, 256> kCrcTable = make_crc_table();

// ---- Little-endian encoding --------------------------------------------------------------

void put_u32(std::string& out, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(char((v >> (8 * i)) & 0xFF));
}
void put_u64(std::string& out, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(char((v >> (8 * i)) & 0xFF));
}
void put_f64(std::string& out, double v) {
  std::uint64_t bits;
  std::memcpy(&bits, &v, 8);
  put_u64(out, bits);
}
void put_f32(std::string& out, float v) {
  std::uint32_t bits;
  std::memcpy(&bits, &v, 4);
  put_u32(out, bits);
}

void put_str(std::string& out, const std::string& s) {
  put_u32(out, std::uint32_t(s.size()));
  out += s;
}

std::uint32_t get_u32(const char* p) {
  std::uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= std::uint32_t(std::uint8_t(p[i])) << (8 * i);
  return v;
}
std::uint64_t get_u64(const char* p) {
  std::uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= std::uint64_t(std::uint8_t(p[i])) << (8 * i);
  return v;
}

/// Reads a payload front to back; every read is bounds-checked.
class PayloadReader {
 public:
  PayloadReader(const char* p, std::size_t n) : p_(p), left_(n) {}
  bool u8(std::uint8_t& v) { return take(1) && (v = std::uint8_t(p_[-1]), true); }
  bool u32(std::uint32_t& v) { return take(4) && (v = get_u32(p_ - 4), true); }
  bool i32(int& v) {
    std::uint32_t u = 0;
    return u32(u) && (v = int(std::int32_t(u)), true);
  }
  bool u64(std::uint64_t& v) { return take(8) && (v = get_u64(p_ - 8), true); }
  bool f64(double& v) {
    std::uint64_t bits;
    return u64(bits) && (std::memcpy(&v, &bits, 8), true);
  }
  bool f32(float& v) {
    std::uint32_t bits;
    return u32(bits) && (std::memcpy(&v, &bits, 4), true);
  }
  bool bytes(std::string& s, std::size_t n) { return take(n) && (s.assign(p_ - n, n), true); }
  bool str(std::string& s) {
    std::uint32_t n = 0;
    return u32(n) && bytes(s, n);
  }
  bool done() const { return left_ == 0; }

 private:
  bool take(std::size_t n) {
    if (n > left_) return false;
    p_ += n;
    left_ -= n;
    return true;
  }
  const char* p_;
  std::size_t left_;
};

enum class RecordKind : std::uint8_t { kDetection = 0, kFrameMark = 1 };

/// One record: length, CRC of (length bytes, payload), payload.
void append_record(std::string& out, const std::string& payload) {
  std::string length;
  put_u32(length, std::uint32_t(payload.size()));
  out += length;
  put_u32(out, crc32(payload.data(), payload.size(), crc32(length.data(), 4)));
  out += payload;
}

std::string encode(const MinedDetection& e) {
  std::string p(1, char(RecordKind::kDetection));
  put_str(p, e.flight_id);
  put_u32(p, std::uint32_t(e.frame));
  for (const double v : {e.box.x, e.box.y, e.box.w, e.box.h}) put_f64(p, v);
  put_f32(p, e.score);
  put_u64(p, std::uint64_t(e.step));
  p.push_back(char(e.label));
  p.push_back(char(e.object_class));
  put_f32(p, e.range_m);
  put_str(p, e.source);
  put_str(p, e.image);
  put_str(p, e.prev_image);
  for (const double v : e.prev_to_cur) put_f64(p, v);
  return p;
}

std::string encode(const FrameMark& m) {
  std::string p(1, char(RecordKind::kFrameMark));
  put_str(p, m.source);
  put_str(p, m.flight_id);
  put_u32(p, std::uint32_t(m.frame));
  return p;
}

/// The fields every version has: flight id to step.
bool decode_core(PayloadReader& r, MinedDetection& e) {
  std::uint64_t step = 0;
  const bool ok = r.str(e.flight_id) && r.i32(e.frame) && r.f64(e.box.x) && r.f64(e.box.y) &&
                  r.f64(e.box.w) && r.f64(e.box.h) && r.f32(e.score) && r.u64(step);
  e.step = std::int64_t(step);
  return ok;
}

/// A version-1 payload: the core fields only, a false positive of training-time mining.
bool decode_v1(const char* p, std::size_t n, MinedDetection& e) {
  PayloadReader r(p, n);
  e.source = "train detect";
  return decode_core(r, e) && r.done();
}

bool decode_detection(PayloadReader& r, MinedDetection& e) {
  std::uint8_t label = 0;
  bool ok = decode_core(r, e) && r.u8(label) && r.u8(e.object_class) && r.f32(e.range_m) &&
            r.str(e.source) && r.str(e.image) && r.str(e.prev_image);
  for (double& v : e.prev_to_cur) ok = ok && r.f64(v);
  e.label = MinedLabel(label);
  return ok && label <= 1 && r.done();
}

bool decode_mark(PayloadReader& r, FrameMark& m) {
  return r.str(m.source) && r.str(m.flight_id) && r.i32(m.frame) && r.done();
}

std::string errno_text() { return std::strerror(errno); }

}  // namespace

std::uint32_t crc32(const void* data, std::size_t size, std::uint32_t crc) {
  const auto* p = static_cast<const std::uint8_t*>(data);
  crc = ~crc;
  for (std::size_t i = 0; i < size; ++i) crc = kCrcTable[(crc ^ p[i]) & 0xFF] ^ (crc >> 8);
  return ~crc;
}

const char* mined_label_name(MinedLabel label) {
  return label == MinedLabel::kTruePositive ? "true_positive" : "false_positive";
}

std::vector<MinedDetection> read_bank(const std::filesystem::path& file) {
  if (!std::filesystem::is_regular_file(file))
    input_error(file.string() + ": no such detection bank (fill one with `airtrack mine`)");
  const HardNegativeBank bank(file);
  return bank.snapshot();
}

MinedDetection mined_detection(const Flight& flight, int prev, int cur, const Detection& det,
                               const cv::Matx33d& prev_to_cur, std::int64_t step,
                               const std::string& source) {
  MinedDetection e;
  e.flight_id = flight.id;
  e.frame = cur;
  e.box = det.box;
  e.score = det.score;
  e.step = step;
  e.source = source;
  e.image = std::filesystem::absolute(flight.image_path(flight.frames[std::size_t(cur)])).string();
  e.prev_image =
      std::filesystem::absolute(flight.image_path(flight.frames[std::size_t(prev)])).string();
  for (int r = 0; r < 9; ++r) e.prev_to_cur[std::size_t(r)] = prev_to_cur.val[r];
  return e;
}

bool MinedDetection::operator==(const MinedDetection& o) const {
  // Bitwise float comparison, so that NaN ranges compare equal to themselves.
  return flight_id == o.flight_id && frame == o.frame && box == o.box && score == o.score &&
         step == o.step && label == o.label && object_class == o.object_class &&
         std::memcmp(&range_m, &o.range_m, sizeof range_m) == 0 && source == o.source &&
         image == o.image && prev_image == o.prev_image && prev_to_cur == o.prev_to_cur;
}

HardNegativeBank::HardNegativeBank(std::filesystem::path file) : file_(std::move(file)) {
  if (!std::filesystem::exists(file_)) {
    // Atomic (temporary + rename), so a crash never leaves a torn header.
    if (file_.has_parent_path()) std::filesystem::create_directories(file_.parent_path());
    std::string header(kMagic, sizeof kMagic);
    put_u32(header, kVersion);
    write_file_atomic(file_, header);
  }
  open_locked();
}

void HardNegativeBank::open_locked() {
  const std::string name = file_.string();
  fd_ = ::open(name.c_str(), O_RDWR | O_APPEND | O_CLOEXEC);
  if (fd_ < 0) runtime_error(name + ": cannot open the bank: " + errno_text());
  try {
    if (::flock(fd_, LOCK_EX | LOCK_NB) != 0)
      runtime_error(name + ": the bank is open in another process (" + errno_text() + ")");
    struct stat st {};
    if (::fstat(fd_, &st) != 0) runtime_error(name + ": cannot stat: " + errno_text());
    std::string bytes(std::size_t(st.st_size), '\0');
    for (std::size_t got = 0; got < bytes.size();) {
      const ssize_t r = ::pread(fd_, bytes.data() + got, bytes.size() - got, off_t(got));
      if (r < 0 && errno == EINTR) continue;
      if (r <= 0) runtime_error(name + ": cannot read the bank: " + errno_text());
      got += std::size_t(r);
    }

    if (bytes.size() < kHeaderSize || std::memcmp(bytes.data(), kMagic, sizeof kMagic) != 0)
      input_error(name + ": not a detection bank (no \"ATHNBANK\" header)");
    const std::uint32_t version = get_u32(bytes.data() + sizeof kMagic);
    if (version != 1 && version != kVersion)
      input_error(name + ": bank version " + std::to_string(version) +
                  ", this build reads versions 1 and " + std::to_string(kVersion));

    const std::size_t pos = parse(bytes, version);
    if (version == 1) {
      // Rewrite in the current format: every entry kept, one atomic rename.
      std::string upgraded(kMagic, sizeof kMagic);
      put_u32(upgraded, kVersion);
      offsets_.clear();
      for (const MinedDetection& e : entries_) {
        offsets_.push_back(upgraded.size());
        append_record(upgraded, encode(e));
      }
      write_file_atomic(file_, upgraded);
      ::close(fd_);
      spdlog::info("{}: upgraded the bank from version 1 to {} ({} entries)", name, kVersion,
                   entries_.size());
      entries_.clear();
      offsets_.clear();
      open_locked();
      return;
    }
    if (pos < bytes.size()) {
      if (::ftruncate(fd_, off_t(pos)) != 0)
        runtime_error(name + ": cannot truncate a torn record: " + errno_text());
      sync("truncate a torn record");
      spdlog::warn(
          "{}: dropped {} bytes from byte {} on (a torn or corrupt record), kept {} entries", name,
          bytes.size() - pos, pos, entries_.size());
    }
    end_ = pos;
    reindex();
  } catch (...) {
    ::close(fd_);
    fd_ = -1;
    throw;
  }
}

std::size_t HardNegativeBank::parse(const std::string& bytes, std::uint32_t version) {
  const std::string name = file_.string();
  std::size_t pos = kHeaderSize;
  while (bytes.size() - pos >= kRecordHeaderSize) {
    const std::uint32_t n = get_u32(bytes.data() + pos);
    if (bytes.size() - pos - kRecordHeaderSize < n) break;  // torn: payload cut short
    const char* payload = bytes.data() + pos + kRecordHeaderSize;
#ifndef AIRTRACK_FUZZ_NO_CRC
    if (crc32(payload, n, crc32(bytes.data() + pos, 4)) != get_u32(bytes.data() + pos + 4))
      break;  // corrupt
#endif
    // (The fuzz build, fuzz/CMakeLists.txt, takes every CRC as valid: a mutated record then
    // reaches the decoder instead of stopping at its checksum.)
    // A record that passes its CRC but does not decode was written wrongly, not torn.
    auto undecodable = [&] {
      input_error(name + ": bank record at byte " + std::to_string(pos) +
                  " has a valid CRC but does not decode");
    };
    MinedDetection e;
    if (version == 1) {
      if (!decode_v1(payload, n, e)) undecodable();
      offsets_.push_back(pos);
      entries_.push_back(std::move(e));
    } else {
      PayloadReader r(payload, n);
      std::uint8_t kind = 0;
      FrameMark m;
      if (!r.u8(kind)) undecodable();
      if (kind == std::uint8_t(RecordKind::kDetection)) {
        if (!decode_detection(r, e)) undecodable();
        offsets_.push_back(pos);
        entries_.push_back(std::move(e));
      } else if (kind == std::uint8_t(RecordKind::kFrameMark)) {
        if (!decode_mark(r, m)) undecodable();
        marks_.emplace(std::make_tuple(m.source, m.flight_id, m.frame), pos);
      } else {
        undecodable();
      }
    }
    pos += kRecordHeaderSize + n;
  }
  return pos;
}

HardNegativeBank::~HardNegativeBank() {
  if (fd_ >= 0) ::close(fd_);
}

bool HardNegativeBank::is_duplicate(const MinedDetection& e) const {
  const auto it = by_frame_.find({e.flight_id, e.frame});
  if (it == by_frame_.end()) return false;
  for (const std::size_t i : it->second)
    if (iou(grown(entries_[i].box), grown(e.box)) >= kDuplicateIou) return true;
  return false;
}

void HardNegativeBank::index(std::size_t i) {
  by_frame_[{entries_[i].flight_id, entries_[i].frame}].push_back(i);
}

void HardNegativeBank::reindex() {
  by_frame_.clear();
  for (std::size_t i = 0; i < entries_.size(); ++i) index(i);
}

void HardNegativeBank::sync(const char* what) const {
  if (::fsync(fd_) != 0)
    runtime_error(file_.string() + ": fsync failed to " + what + ": " + errno_text());
}

void HardNegativeBank::write_all(const std::string& bytes) const {
  for (std::size_t done = 0; done < bytes.size();) {
    const ssize_t r = ::write(fd_, bytes.data() + done, bytes.size() - done);
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) runtime_error(file_.string() + ": cannot append to the bank: " + errno_text());
    done += std::size_t(r);
  }
}

std::size_t HardNegativeBank::add(const std::vector<MinedDetection>& entries,
                                  const std::vector<FrameMark>& marks) {
  std::lock_guard<std::mutex> lock(mutex_);
  const std::size_t before = entries_.size();
  std::string records;
  for (const auto& e : entries) {
    if (is_duplicate(e)) continue;
    offsets_.push_back(end_ + records.size());
    append_record(records, encode(e));
    entries_.push_back(e);
    index(entries_.size() - 1);
  }
  std::vector<std::tuple<std::string, std::string, int>> new_marks;
  for (const FrameMark& m : marks) {
    auto key = std::make_tuple(m.source, m.flight_id, m.frame);
    if (marks_.count(key)) continue;
    marks_.emplace(key, end_ + records.size());
    new_marks.push_back(std::move(key));
    append_record(records, encode(m));
  }
  if (records.empty()) return 0;
  try {
    write_all(records);
    sync("append entries");
  } catch (...) {
    // Keep memory equal to what the file is known to hold; the next open drops any torn tail.
    entries_.resize(before);
    offsets_.resize(before);
    for (const auto& k : new_marks) marks_.erase(k);
    reindex();
    if (::ftruncate(fd_, off_t(end_)) != 0)
      spdlog::warn("{}: cannot cut back a failed append: {}", file_.string(), errno_text());
    throw;
  }
  end_ += records.size();
  return entries_.size() - before;
}

bool HardNegativeBank::is_marked(const std::string& source, const std::string& flight_id,
                                 int frame) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return marks_.count(std::make_tuple(source, flight_id, frame)) > 0;
}

std::size_t HardNegativeBank::marks() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return marks_.size();
}

void HardNegativeBank::truncate(std::size_t count) {
  std::lock_guard<std::mutex> lock(mutex_);
  if (count > entries_.size())
    input_error(file_.string() + ": cannot rewind the bank to " + std::to_string(count) +
                " entries: it holds " + std::to_string(entries_.size()));
  if (count == entries_.size()) return;
  const std::uint64_t end = offsets_[count];
  if (::ftruncate(fd_, off_t(end)) != 0)
    runtime_error(file_.string() + ": cannot truncate the bank: " + errno_text());
  sync("truncate");
  entries_.resize(count);
  offsets_.resize(count);
  for (auto it = marks_.begin(); it != marks_.end();)
    it = it->second >= end ? marks_.erase(it) : std::next(it);
  end_ = end;
  reindex();
}

std::size_t HardNegativeBank::size() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return entries_.size();
}

const MinedDetection& HardNegativeBank::operator[](std::size_t i) const {
  std::lock_guard<std::mutex> lock(mutex_);
  return entries_.at(i);
}

const std::vector<MinedDetection>& HardNegativeBank::entries() const { return entries_; }

std::vector<MinedDetection> HardNegativeBank::snapshot() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return entries_;
}

}  // namespace airtrack::data
