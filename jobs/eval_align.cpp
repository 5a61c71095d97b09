#include "jobs/eval_align.hpp"

#include <spdlog/spdlog.h>

#include "core/error.hpp"
#include "data/aot.hpp"
#include "data/split.hpp"
#include "models/checkpoint.hpp"
#include "models/inference.hpp"
#include "recipe/align.hpp"

namespace airtrack::jobs {

pipeline::AlignEvalResult evaluate_aligner(const std::filesystem::path& checkpoint,
                                           const std::filesystem::path& data_root,
                                           const AlignEvalOptions& options, c10::Device device) {
  models::CheckpointInfo info;
  models::FlowNet net = models::load_flownet(checkpoint, device, &info);
  const auto config = recipe::config_of<recipe::AlignConfig>(info, checkpoint.string());
  pipeline::AlignerParams params;
  params.confidence_threshold = options.confidence_threshold >= 0 ? options.confidence_threshold
                                                                  : config.confidence_threshold;
  params.lk = config.sample.lk;
  params.passes = options.passes;
  params.refine = options.refine;
  params.first_pass_scale = options.first_pass_scale;
  models::InferenceConfig ic;
  ic.precision = options.precision;
  ic.channels_last = options.precision != "fp32";
  const pipeline::Aligner aligner(params, net, models::Inference::resolve(ic, device));
  const data::Dataset dataset = data::select_split(
      data::read_aot(data_root, config.reader), options.split, config.split(), data_root.string());
  if (dataset.flights.empty())
    input_error(data_root.string() + ": --split " + options.split + ": no flights to evaluate");
  spdlog::info("eval align: {} flights ({} split), {} frames", dataset.flights.size(),
               options.split, dataset.num_frames());
  return pipeline::evaluate_alignment(dataset, aligner, options.max_pairs);
}

}  // namespace airtrack::jobs
