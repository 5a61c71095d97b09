#include "data/split.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <string>

#include "core/error.hpp"

namespace airtrack::data {
namespace {

// FNV-1a over the id, then a splitmix64 finaliser mixed with the seed: a stable per-flight key,
// the same on every machine and standard library (std::hash is neither).
std::uint64_t flight_key(const std::string& id, std::uint64_t seed) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : id) h = (h ^ c) * 1099511628211ull;
  std::uint64_t z = h + seed * 0x9E3779B97F4A7C15ull + 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

std::vector<int> all_or(const Dataset& d, const std::vector<int>& flights) {
  if (!flights.empty()) {
    for (int f : flights)
      if (f < 0 || std::size_t(f) >= d.flights.size())
        runtime_error("flight index " + std::to_string(f) + " out of range (dataset has " +
                      std::to_string(d.flights.size()) + " flights)");
    return flights;
  }
  std::vector<int> all(d.flights.size());
  std::iota(all.begin(), all.end(), 0);
  return all;
}

}  // namespace

Split split_flights(const Dataset& dataset, const SplitParams& params) {
  if (!(params.val_fraction >= 0 && params.val_fraction <= 1))
    config_error("split: val_fraction: expected a value in [0, 1], got " +
                 std::to_string(params.val_fraction));
  const int n = int(dataset.flights.size());
  int n_val = int(std::lround(params.val_fraction * n));
  if (params.val_fraction > 0 && n >= 2) n_val = std::max(n_val, 1);
  if (n_val >= n && n >= 2 && params.val_fraction < 1) n_val = n - 1;
  n_val = std::min(n_val, n);

  std::vector<int> order(std::size_t(n), 0);
  std::iota(order.begin(), order.end(), 0);
  std::vector<std::uint64_t> key(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) key[std::size_t(i)] = flight_key(dataset.flights[i].id, params.seed);
  // Ties (equal keys) fall back to the id, so the result never depends on the file order.
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    if (key[a] != key[b]) return key[a] < key[b];
    return dataset.flights[a].id < dataset.flights[b].id;
  });
  Split s;
  s.val.assign(order.begin(), order.begin() + n_val);
  s.train.assign(order.begin() + n_val, order.end());
  std::sort(s.val.begin(), s.val.end());
  std::sort(s.train.begin(), s.train.end());
  return s;
}

Split held_out_flights(const Dataset& dataset, const SplitParams& params,
                       const std::string& where) {
  Split s = split_flights(dataset, params);
  const std::size_t n = dataset.flights.size();
  auto problem = [&](const char* what) {
    char v[32];
    std::snprintf(v, sizeof v, "%g", params.val_fraction);
    config_error(where + ": data.val_fraction " + v + " " + what + " of its " + std::to_string(n) +
                 " flight" + (n == 1 ? "" : "s") +
                 " (set data.val_fraction 0 to train without validation)");
  };
  if (params.val_fraction > 0 && s.val.empty()) problem("holds out no flight");
  if (params.val_fraction > 0 && s.train.empty() && n > 0) problem("leaves no flight to train on");
  return s;
}

Dataset select_split(const Dataset& dataset, const std::string& split, const SplitParams& params,
                     const std::string& where) {
  if (split == "all") return dataset;
  if (split != "train" && split != "val")
    config_error("split: expected all, train or val, got '" + split + "'");
  const Split s = held_out_flights(dataset, params, where);
  return subset(dataset, split == "val" ? s.val : s.train);
}

Dataset subset(const Dataset& dataset, const std::vector<int>& flights) {
  Dataset out;
  out.roots = dataset.roots;
  for (int f : flights) {
    if (f < 0 || std::size_t(f) >= dataset.flights.size())
      runtime_error("flight index " + std::to_string(f) + " out of range (dataset has " +
                    std::to_string(dataset.flights.size()) + " flights)");
    out.flights.push_back(dataset.flights[std::size_t(f)]);
  }
  return out;
}

bool are_neighbours(const Flight& flight, int prev, int cur, int max_frame_gap) {
  const Frame& a = flight.frames[std::size_t(prev)];
  const Frame& b = flight.frames[std::size_t(cur)];
  const int di = b.index - a.index;
  if (di < 1 || di > max_frame_gap) return false;
  // Frame numbers alone miss a recording that restarted with fresh numbers; times catch it.
  const double period_ns = 1e9 / flight.fps;
  const double dt = double(b.time_ns - a.time_ns);
  return dt > 0 && dt <= (max_frame_gap + 0.5) * period_ns;
}

std::vector<FramePair> index_pairs(const Dataset& dataset, const std::vector<int>& flights,
                                   const SequenceParams& params) {
  if (params.max_frame_gap < 1)
    config_error("max_frame_gap: expected a value >= 1, got " +
                 std::to_string(params.max_frame_gap));
  std::vector<FramePair> pairs;
  for (int f : all_or(dataset, flights)) {
    const Flight& flight = dataset.flights[std::size_t(f)];
    for (int i = 1; i < int(flight.frames.size()); ++i)
      if (are_neighbours(flight, i - 1, i, params.max_frame_gap)) pairs.push_back({f, i - 1, i});
  }
  return pairs;
}

std::vector<Clip> index_clips(const Dataset& dataset, const std::vector<int>& flights,
                              const ClipParams& params) {
  if (params.length < 1 || params.stride < 1 || params.max_frame_gap < 1)
    config_error("clips: length, stride and max_frame_gap must be >= 1, got " +
                 std::to_string(params.length) + ", " + std::to_string(params.stride) + ", " +
                 std::to_string(params.max_frame_gap));
  std::vector<Clip> clips;
  for (int f : all_or(dataset, flights)) {
    const Flight& flight = dataset.flights[std::size_t(f)];
    const int n = int(flight.frames.size());
    int run_start = 0;
    for (int i = 1; i <= n; ++i) {
      if (i < n && are_neighbours(flight, i - 1, i, params.max_frame_gap)) continue;
      // [run_start, i) is a run of neighbours.
      for (int s = run_start; s + params.length <= i; s += params.stride)
        clips.push_back({f, s, params.length});
      run_start = i;
    }
  }
  return clips;
}

}  // namespace airtrack::data
