#pragma once
// Train / validation splits by flight, and indices of frame pairs and short clips, built from
// the annotations alone (no image is opened).

#include <cstdint>
#include <string>
#include <vector>

#include "data/dataset.hpp"

namespace airtrack::data {

struct SplitParams {
  /// Share of flights held out for validation; the paper uses a 90/10 train/val split
  /// (section 5, "Dataset").
  double val_fraction = 0.1;
  std::uint64_t seed = 0;
};

/// Flights by index into Dataset::flights, each list ascending. No flight is in both.
struct Split {
  std::vector<int> train, val;
};

/// Splits flights, never frames, so no flight's frames leak from training into validation.
/// `round(val_fraction * n)` flights go to validation (at least one when val_fraction > 0 and
/// there are two or more flights; never all of them). Which ones depends only on the seed and the
/// flight ids, not on their order or on which parts were read.
Split split_flights(const Dataset& dataset, const SplitParams& params = {});

/// The split of a run as every job that reads the run makes it (training, validation, `eval`,
/// `mine --set split=val`, `track`): split_flights, checked. `params.val_fraction` 0 means no
/// validation (val is empty). A config Error naming `data.val_fraction`, its value and the
/// flight count when a val_fraction > 0 holds out no flight (fewer than two flights) or leaves
/// none to train on. `where` names the data in the message (the dataset root, a bank).
Split held_out_flights(const Dataset& dataset, const SplitParams& params, const std::string& where);

/// The flights of `split` of a run: "all" (every flight), or the run's "train" or "val" flights
/// (held_out_flights). A config Error for another name.
Dataset select_split(const Dataset& dataset, const std::string& split, const SplitParams& params,
                     const std::string& where);

/// A copy of `dataset` holding exactly the given flights, in the given order (none: no flight).
Dataset subset(const Dataset& dataset, const std::vector<int>& flights);

/// Consecutive frames of one flight count as neighbours when their `blob.frame` numbers differ
/// by 1..max_frame_gap and their times by at most (max_frame_gap + 0.5) frame periods; anything
/// else is a gap (dropped frames, a restart of the recording).
struct SequenceParams {
  int max_frame_gap = 1;
};

/// Indices into Dataset::flights[flight].frames.
struct FramePair {
  int flight = 0;
  int prev = 0;  ///< frame t-1
  int cur = 0;   ///< frame t
  bool operator==(const FramePair& o) const {
    return flight == o.flight && prev == o.prev && cur == o.cur;
  }
};

/// Every neighbouring (t-1, t) pair of the given flights (all flights when `flights` is empty),
/// flights in the given order, frames in time order.
std::vector<FramePair> index_pairs(const Dataset& dataset, const std::vector<int>& flights = {},
                                   const SequenceParams& params = {});

struct ClipParams {
  int length = 5;         ///< frames per clip
  int stride = 5;         ///< frames between the starts of successive clips within a run
  int max_frame_gap = 1;  ///< as SequenceParams::max_frame_gap
};

/// Frames [first, first + length) of one flight, all neighbours of each other.
struct Clip {
  int flight = 0;
  int first = 0;
  int length = 0;
  bool operator==(const Clip& o) const {
    return flight == o.flight && first == o.first && length == o.length;
  }
};

/// Clips of `length` neighbouring frames, starting every `stride` frames within each run of
/// neighbours; a gap starts a new run, so no clip spans one. Runs shorter than `length` give none.
std::vector<Clip> index_clips(const Dataset& dataset, const std::vector<int>& flights = {},
                              const ClipParams& params = {});

/// True when frames `prev` and `cur` of `flight` are neighbours in the sense of SequenceParams.
bool are_neighbours(const Flight& flight, int prev, int cur, int max_frame_gap = 1);

}  // namespace airtrack::data
