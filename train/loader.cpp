#include "train/loader.hpp"

#include "core/error.hpp"
#include "core/fs.hpp"
#include "core/log.hpp"
#include "data/check.hpp"
#include "data/split.hpp"
#include "train/distributed.hpp"
#include "train/trainer.hpp"

namespace airtrack::train {

void check_run_folder(const std::filesystem::path& out, bool resume, bool init,
                      const DistContext* dist) {
  if (resume && init) usage_error("--resume and --init exclude each other");
  if (resume) {
    if (!std::filesystem::exists(models::last_checkpoint(out)))
      usage_error("--resume: " + models::last_checkpoint(out).string() + " does not exist");
  } else if (!dist || dist->is_main()) {
    std::error_code ec;
    if (std::filesystem::exists(out, ec) && std::filesystem::is_directory(out, ec) &&
        !std::filesystem::is_empty(out, ec))
      usage_error(out.string() +
                  ": folder exists and is not empty (pass --resume to continue its run, or "
                  "choose a new --out)");
  }
}

void make_run_folder(const std::filesystem::path& out, bool resume, DistContext* dist) {
  if (!dist || dist->is_main()) {
    if (!resume) prepare_output_dir(out, /*overwrite=*/false);
    add_log_file(out / "log.txt");
  }
  if (dist) dist->barrier("run folder " + out.string());
}

RunData open_run(const std::filesystem::path& out, bool resume, bool init,
                 const std::filesystem::path& data_root, const data::ReaderConfig& reader,
                 const data::SplitParams& split, DistContext* dist) {
  check_run_folder(out, resume, init, dist);
  RunData d;
  d.all = data::read_aot(data_root, reader);
  const data::Split s = data::held_out_flights(d.all, split, data_root.string());
  data::preflight(d.all, reader, "preflight of " + data_root.string());  // before anything is made
  make_run_folder(out, resume, dist);
  d.train = data::subset(d.all, s.train);
  d.val = data::subset(d.all, s.val);
  return d;
}

std::mt19937_64 step_rng(std::int64_t seed, std::int64_t step, std::int64_t stream) {
  std::seed_seq seq{std::uint64_t(seed), std::uint64_t(step), std::uint64_t(stream)};
  return std::mt19937_64(seq);
}

}  // namespace airtrack::train
