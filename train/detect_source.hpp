#pragma once
// The data of `train detect`: crops of aligned frame pairs (t-1, t) with their CenterTrack
// targets (data/det_crops.hpp, data/det_targets.hpp), drawn as a pure function of the step, and
// collated into batches without ATen operators (they run in loader threads).

#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include <c10/core/Device.h>
#include <torch/types.h>
#include <opencv2/core.hpp>

#include "core/types.hpp"
#include "data/dataset.hpp"
#include "data/det_crops.hpp"
#include "data/det_targets.hpp"
#include "data/hard_negative_bank.hpp"
#include "losses/det_loss.hpp"
#include "pipeline/aligned_pairs.hpp"
#include "pipeline/aligner.hpp"
#include "recipe/detect.hpp"
#include "train/distributed.hpp"

namespace airtrack::train {

/// One crop of a batch: where it came from (for mining) and its truth in crop pixels.
struct CropInfo {
  int flight = 0, frame = 0;  ///< frame t, indices into the dataset
  /// Where the crop was cut (crops.scale_*: frame point p is at scale * p - rect.tl()); the rect
  /// may extend past the resized frame (zero padding).
  data::CropWindow window;
  data::CropKind kind = data::CropKind::kRandom;
  std::vector<Box> truth;  ///< objects of frame t, crop pixels
  int target = -1;  ///< a positive crop: the index in `truth` of the aircraft it was cut around
  cv::Matx33d prev_to_cur = cv::Matx33d::eye();  ///< the alignment the crop was cut with
};

struct DetSample {
  cv::Mat cur, prev;  ///< CV_8UC1 crop of I_t and of I_{t-1} warped onto I_t
  data::DetTargets targets;
  CropInfo info;
};

struct DetBatch {
  torch::Tensor input;  ///< [B, 2, H, W] in [0, 1]
  losses::DetLossTargets targets;
  std::vector<CropInfo> crops;
};

/// Stacks samples into a batch: images to [B, 2, H, W], heatmaps to [B, 1, h, w], target slots
/// to [B, M, C]. Plain copies into fresh tensors (see models::pair_tensor for why no ATen
/// operator).
DetBatch collate(std::vector<DetSample>& samples);

/// The targets on `device`.
losses::DetLossTargets to_device(const losses::DetLossTargets& t, c10::Device device);

/// The aligned pairs and positives of one split; draws the crops of a batch. Thread-safe for
/// the loader threads (AlignedPairs caches under its own lock).
class DetSource {
 public:
  DetSource(const data::Dataset& dataset, const recipe::DetectConfig& config,
            const pipeline::Aligner* aligner);

  const data::Dataset& dataset() const { return pairs_.dataset(); }
  pipeline::AlignedPairs& aligned() { return pairs_; }
  bool empty() const { return pairs_.size() == 0; }
  std::size_t num_pairs() const { return pairs_.size(); }
  /// Distinct frames the reader skipped so far (reader.missing_images "skip").
  std::int64_t skipped_frames() const { return pairs_.skipped_frames(); }
  bool has_positives() const { return !positives_.empty(); }
  const std::vector<data::FramePair>& pairs() const { return pairs_.pairs(); }
  /// The pair whose frame t is `frame` of flight `flight` (it exists for every crop drawn).
  const data::FramePair& pair_of(int flight, int frame) const {
    return pairs_.pairs()[std::size_t(pairs_.pair_of(flight, frame))];
  }
  const data::Frame& frame(int flight, int index) const { return pairs_.frame(flight, index); }

  /// Samples [shard.begin, shard.end) of the batch of `step`, a pure function of (seed, step,
  /// eligible bank entries): every rank plans the whole batch (cheap: which pair, where), and
  /// cuts and renders only its shard.
  DetBatch batch(std::int64_t step, const std::vector<data::MinedDetection>& bank, Shard shard);
  /// One crop of the given kind, at the frame's own scale (validation).
  DetSample draw(data::CropKind kind, const std::vector<data::MinedDetection>& bank,
                 std::mt19937_64& rng);

 private:
  /// Where a crop of the given kind comes from: all the randomness of a crop, none of the work.
  struct CropPlan {
    int pair = 0;
    data::CropWindow window;
    data::CropKind kind = data::CropKind::kRandom;
    int object = -1;  ///< a positive crop's aircraft, an index into frame t's objects
  };
  const Box& object_box(int pair, int object) const {
    const data::FramePair& fp = pairs()[std::size_t(pair)];
    return frame(fp.flight, fp.cur).objects[std::size_t(object)].box;
  }
  /// A crop of the frame resized by `scale`.
  CropPlan plan(data::CropKind kind, const std::vector<data::MinedDetection>& bank, double scale,
                std::mt19937_64& rng);
  /// The crop `window` of pair `p`: I_t, I_{t-1} warped by the alignment, targets, truth.
  DetSample sample(int p, data::CropWindow window, data::CropKind kind, int object);

  const recipe::DetectConfig& config_;
  pipeline::AlignedPairs pairs_;
  std::vector<std::pair<int, int>> positives_;  ///< (pair, object)
  /// Running sums of the positives' weights (crops.positive_size_power); empty: uniform.
  std::vector<double> positive_cumulative_;
  std::map<std::string, int> flight_index_;
};

}  // namespace airtrack::train
