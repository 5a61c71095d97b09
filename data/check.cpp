#include "data/check.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <fstream>
#include <optional>
#include <set>
#include <sstream>
#include <thread>
#include <tuple>

#include <spdlog/spdlog.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "core/progress.hpp"
#include "core/runtime.hpp"
#include "data/sidecar.hpp"

namespace airtrack::data {

namespace {

constexpr std::array<unsigned char, 8> kPngSignature = {0x89, 'P',  'N',  'G',
                                                        '\r', '\n', 0x1a, '\n'};
// The last chunk of every complete PNG: length 0, "IEND", its CRC.
constexpr std::array<unsigned char, 12> kPngEnd = {0,   0,   0,    0,    'I',  'E',
                                                   'N', 'D', 0xae, 0x42, 0x60, 0x82};

std::uint32_t big_endian(const unsigned char* p) {
  return std::uint32_t(p[0]) << 24 | std::uint32_t(p[1]) << 16 | std::uint32_t(p[2]) << 8 | p[3];
}

}  // namespace

std::vector<Problem> check_image_file(const std::filesystem::path& path, int width, int height) {
  const std::string file = path.string();
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) {
    std::error_code ec;
    return {{file, std::filesystem::exists(path, ec) ? "unreadable image" : "missing image", ""}};
  }
  const std::streamoff size = in.tellg();
  // Signature (8) + IHDR length and type (8) + width, height (8) + depth, colour type (2).
  std::array<unsigned char, 26> head{};
  in.seekg(0);
  if (size < std::streamoff(head.size() + kPngEnd.size()) ||
      !in.read(reinterpret_cast<char*>(head.data()), head.size()))
    return {{file, "not a PNG: too short", std::to_string(size) + " bytes"}};
  if (!std::equal(kPngSignature.begin(), kPngSignature.end(), head.begin()) ||
      std::string(reinterpret_cast<const char*>(head.data()) + 12, 4) != "IHDR")
    return {{file, "not a PNG: no PNG signature and IHDR chunk", ""}};
  std::vector<Problem> out;
  const std::uint32_t w = big_endian(&head[16]), h = big_endian(&head[20]);
  if (width > 0 && height > 0 && (int(w) != width || int(h) != height))
    out.push_back({file, "image size differs from the groundtruth's metadata",
                   std::to_string(w) + "x" + std::to_string(h) + ", metadata " +
                       std::to_string(width) + "x" + std::to_string(height)});
  if (head[24] != 8 || head[25] != 0)
    out.push_back(
        {file, "not 8-bit grayscale",
         "bit depth " + std::to_string(head[24]) + ", colour type " + std::to_string(head[25])});
  std::array<unsigned char, 12> tail{};
  in.seekg(size - std::streamoff(tail.size()));
  if (!in.read(reinterpret_cast<char*>(tail.data()), tail.size()) || tail != kPngEnd)
    out.push_back({file, "truncated PNG: it does not end with the IEND chunk",
                   std::to_string(size) + " bytes"});
  return out;
}

namespace {

// The boxes of one frame: finite, non-negative in size, inside the frame with 1 px of slack.
void check_boxes(const Flight& flight, const Frame& frame, const std::string& groundtruth,
                 std::vector<Problem>& out) {
  constexpr double kSlack = 1.0;
  for (const Object& o : frame.objects) {
    const Box& b = o.box;
    const bool finite =
        std::isfinite(b.x) && std::isfinite(b.y) && std::isfinite(b.w) && std::isfinite(b.h);
    const bool inside = finite && b.w >= 0 && b.h >= 0 && b.x >= -kSlack && b.y >= -kSlack &&
                        b.right() <= flight.width + kSlack && b.bottom() <= flight.height + kSlack;
    if (inside) continue;
    std::ostringstream v;
    v << "[" << b.x << ", " << b.y << ", " << b.w << ", " << b.h << "] in a " << flight.width << "x"
      << flight.height << " frame";
    out.push_back({groundtruth,
                   "flight " + flight.id + ", frame " + std::to_string(frame.index) + ", " + o.id +
                       ": box " + (finite ? "outside its frame" : "not finite"),
                   v.str()});
  }
}

// A flight's sidecar, when it has one: parses, and describes this flight frame by frame.
void check_sidecar(const Flight& flight, std::int64_t& sidecars, std::vector<Problem>& out) {
  const std::string file = sidecar_path(flight).string();
  std::optional<FlightTruth> truth;
  try {
    truth = read_flight_truth(flight);
  } catch (const Error& e) {
    out.push_back({file, "sidecar does not parse", e.what()});
    return;
  }
  if (!truth) return;
  ++sidecars;
  if (truth->flight_id != flight.id)
    out.push_back({file, "sidecar of another flight", "flight_id " + truth->flight_id});
  if (truth->width != flight.width || truth->height != flight.height)
    out.push_back({file, "sidecar camera size differs from the groundtruth's metadata",
                   std::to_string(truth->width) + "x" + std::to_string(truth->height)});
  if (truth->frames.size() != flight.frames.size()) {
    out.push_back({file, "sidecar frame count differs from the groundtruth's",
                   std::to_string(truth->frames.size()) + ", groundtruth " +
                       std::to_string(flight.frames.size())});
    return;
  }
  for (std::size_t i = 0; i < flight.frames.size(); ++i)
    if (truth->frames[i].time_ns != flight.frames[i].time_ns) {
      out.push_back({file, "sidecar frame time differs from the groundtruth's",
                     "frame " + std::to_string(flight.frames[i].index) + ": " +
                         std::to_string(truth->frames[i].time_ns) + ", groundtruth " +
                         std::to_string(flight.frames[i].time_ns)});
      return;
    }
}

struct FrameRef {
  const Flight* flight;
  const Frame* frame;
};

}  // namespace

std::string describe(const Problem& p) {
  return p.file + ": " + p.what + (p.value.empty() ? "" : ": " + p.value);
}

CheckReport check_dataset(const Dataset& dataset, const CheckOptions& options) {
  const auto start = std::chrono::steady_clock::now();
  CheckReport report;
  std::vector<FrameRef> frames;
  for (const Flight& f : dataset.flights)
    for (const Frame& fr : f.frames) frames.push_back({&f, &fr});
  report.flights = std::int64_t(dataset.flights.size());
  report.frames = std::int64_t(frames.size());

  const int threads = std::max(
      1, std::min(options.threads > 0 ? options.threads : hardware_threads(), int(frames.size())));
  std::vector<std::vector<Problem>> found(threads);
  std::vector<std::int64_t> boxes(threads, 0);
  std::atomic<std::size_t> next{0};
  std::optional<Progress> progress;
  if (options.progress) progress.emplace("data check", report.frames, "frames");
  auto work = [&](int t) {
    for (std::size_t i = next++; i < frames.size(); i = next++) {
      const Flight& fl = *frames[i].flight;
      const Frame& fr = *frames[i].frame;
      const std::filesystem::path path = fl.image_path(fr);
      std::vector<Problem> p = check_image_file(path, fl.width, fl.height);
      if (p.empty() && options.decode && cv::imread(path.string(), cv::IMREAD_UNCHANGED).empty())
        p.push_back({path.string(), "does not decode", ""});
      if (options.boxes)  // the flight's part root is two folders above its images
        check_boxes(fl, fr, groundtruth_path(fl.image_dir.parent_path().parent_path()).string(), p);
      boxes[t] += std::int64_t(fr.objects.size());
      found[t].insert(found[t].end(), p.begin(), p.end());
      if (progress) progress->advance();
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(work, t);
  work(0);
  for (std::thread& t : pool) t.join();
  if (progress) progress->finish();

  for (int t = 0; t < threads; ++t) {
    report.boxes += boxes[t];
    report.problems.insert(report.problems.end(), found[t].begin(), found[t].end());
  }
  if (options.sidecars)
    for (const Flight& f : dataset.flights) check_sidecar(f, report.sidecars, report.problems);
  std::stable_sort(report.problems.begin(), report.problems.end(),
                   [](const Problem& a, const Problem& b) {
                     return std::tie(a.file, a.what) < std::tie(b.file, b.what);
                   });
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return report;
}

Json to_json(const CheckReport& r) {
  Json problems = Json::array();
  for (const Problem& p : r.problems)
    problems.push_back({{"file", p.file}, {"what", p.what}, {"value", p.value}});
  return {{"flights", r.flights},   {"frames", r.frames},   {"boxes", r.boxes},
          {"sidecars", r.sidecars}, {"seconds", r.seconds}, {"ok", r.ok()},
          {"problems", problems}};
}

std::string format_report(const CheckReport& r, std::size_t max_problems) {
  std::ostringstream s;
  s << "data check: " << r.flights << " flights, " << r.frames << " frames, " << r.boxes
    << " boxes, " << r.sidecars
    << " sidecars: " << (r.ok() ? "no problem" : std::to_string(r.problems.size()) + " problem(s)")
    << "\n";
  for (std::size_t i = 0; i < std::min(max_problems, r.problems.size()); ++i)
    s << "  " << describe(r.problems[i]) << "\n";
  if (r.problems.size() > max_problems)
    s << "  ... and " << r.problems.size() - max_problems << " more (--json lists them all)\n";
  return s.str();
}

std::int64_t preflight(Dataset& dataset, const ReaderConfig& reader, const std::string& job) {
  CheckOptions o;
  o.decode = false;
  o.boxes = false;
  o.sidecars = false;
  o.progress = false;
  const CheckReport r = check_dataset(dataset, o);
  if (r.ok()) {
    spdlog::debug("{}: preflight: {} frames checked in {:.2f} s", job, r.frames, r.seconds);
    return 0;
  }
  std::set<std::string> bad;
  for (const Problem& p : r.problems) bad.insert(p.file);
  if (reader.missing_images != "skip") {
    const std::string more = r.problems.size() > 1
                                 ? " (and " + std::to_string(r.problems.size() - 1) +
                                       " more problem(s) in " + std::to_string(bad.size()) +
                                       " file(s); `airtrack data check` lists them)"
                                 : " (`airtrack data check` checks the whole dataset)";
    input_error(job + ": " + describe(r.problems.front()) + more +
                "; set reader.missing_images=skip to run without the bad frames");
  }
  std::int64_t dropped = 0;
  for (Flight& f : dataset.flights) {
    const std::size_t before = f.frames.size();
    f.frames.erase(
        std::remove_if(f.frames.begin(), f.frames.end(),
                       [&](const Frame& fr) { return bad.count(f.image_path(fr).string()) > 0; }),
        f.frames.end());
    dropped += std::int64_t(before - f.frames.size());
  }
  spdlog::warn(
      "{}: {} frame(s) fail the preflight and are left out (reader.missing_images "
      "skip); the first: {}",
      job, dropped, describe(r.problems.front()));
  return dropped;
}

}  // namespace airtrack::data
