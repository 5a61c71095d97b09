// Benchmark of `airtrack generate` at full resolution: generation (render + PNG encode + write)
// against cv::imwrite alone of the same frames, both on the same threads (bench/generator.sh).
#include <atomic>
#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "core/config.hpp"
#include "core/fs.hpp"
#include "data/synth/generator.hpp"

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

/// CPU seconds of this process, all threads: unlike wall time, hardly affected by other jobs on
/// a shared machine.
double cpu_seconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return double(ts.tv_sec) + 1e-9 * double(ts.tv_nsec);
}

int main(int argc, char** argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: generator_bench OUT_DIR FRAMES [THREADS] [WIDTH HEIGHT]\n");
    return 2;
  }
  const fs::path out = argv[1];
  airtrack::data::synth::GenerateConfig c;
  c.flights = 1;
  c.frames_per_flight = std::stoi(argv[2]);
  c.output.threads = argc > 3 ? std::stoi(argv[3]) : 2;
  c.camera.width = argc > 5 ? std::stoi(argv[4]) : 2448;
  c.camera.height = argc > 5 ? std::stoi(argv[5]) : 2048;
  c.intruders.min_per_flight = 2, c.intruders.max_per_flight = 3;
  c.distractors.birds_per_flight = 2;
  fs::remove_all(out);
  const double c_gen0 = cpu_seconds();
  const auto summary = airtrack::data::synth::generate_dataset(c, out / "gen", false);
  const double c_gen = cpu_seconds() - c_gen0;

  // The same frames, decoded into memory, then only encoded and written.
  std::vector<fs::path> files;
  for (const auto& e : fs::recursive_directory_iterator(out / "gen" / "Images"))
    if (e.path().extension() == ".png") files.push_back(e.path());
  std::sort(files.begin(), files.end());
  std::vector<cv::Mat> frames;
  for (const auto& f : files) frames.push_back(cv::imread(f.string(), cv::IMREAD_GRAYSCALE));
  fs::create_directories(out / "imwrite");
  cv::setNumThreads(1);
  std::atomic<int> next{0};
  const double c_write0 = cpu_seconds();
  const auto t0 = Clock::now();
  std::vector<std::thread> pool;
  for (int t = 0; t < c.output.threads; ++t)
    pool.emplace_back([&] {
      for (int i = next++; i < int(frames.size()); i = next++)
        cv::imwrite((out / "imwrite" / files[i].filename()).string(), frames[i],
                    {cv::IMWRITE_PNG_COMPRESSION, c.output.png_compression});
    });
  for (auto& th : pool) th.join();
  const double t_write = std::chrono::duration<double>(Clock::now() - t0).count();
  const double c_write = cpu_seconds() - c_write0;
  // And exactly the generator's own output path: cv::imencode + write_file_atomic.
  fs::create_directories(out / "encode");
  next = 0;
  const double c_encode0 = cpu_seconds();
  const auto t1 = Clock::now();
  pool.clear();
  for (int t = 0; t < c.output.threads; ++t)
    pool.emplace_back([&] {
      std::vector<uchar> png;
      for (int i = next++; i < int(frames.size()); i = next++) {
        cv::imencode(".png", frames[i], png,
                     {cv::IMWRITE_PNG_COMPRESSION, c.output.png_compression});
        airtrack::write_file_atomic(
            out / "encode" / files[i].filename(),
            std::string_view(reinterpret_cast<const char*>(png.data()), png.size()), false);
      }
    });
  for (auto& th : pool) th.join();
  const double t_encode = std::chrono::duration<double>(Clock::now() - t1).count();
  const double c_encode = cpu_seconds() - c_encode0;
  std::uintmax_t bytes = 0;
  for (const auto& f : files) bytes += fs::file_size(f);
  // One machine-readable line for the script.
  std::printf(
      "frames=%lld width=%d height=%d threads=%d png=%d gen_s=%.3f imwrite_s=%.3f "
      "encode_s=%.3f gen_cpu_s=%.3f imwrite_cpu_s=%.3f encode_cpu_s=%.3f mb_per_frame=%.2f\n",
      static_cast<long long>(summary.frames), c.camera.width, c.camera.height, c.output.threads,
      c.output.png_compression, summary.seconds, t_write, t_encode, c_gen, c_write, c_encode,
      bytes / 1e6 / double(files.size()));
  fs::remove_all(out);
  return 0;
}
