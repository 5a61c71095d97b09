// Flight splits and the frame-pair / clip indices.
#include "data/split.hpp"

#include <algorithm>
#include <set>

#include <gtest/gtest.h>

#include "core/error.hpp"

namespace airtrack::data {
namespace {

Dataset flights(int n) {
  Dataset d;
  for (int i = 0; i < n; ++i) {
    Flight f;
    f.id = "flight" + std::to_string(i);
    d.flights.push_back(f);
  }
  return d;
}

std::set<std::string> ids(const Dataset& d, const std::vector<int>& idx) {
  std::set<std::string> s;
  for (int i : idx) s.insert(d.flights[i].id);
  return s;
}

TEST(Split, NinetyTenDisjointAndComplete) {
  const Dataset d = flights(20);
  const Split s = split_flights(d);
  EXPECT_EQ(s.val.size(), 2u);
  EXPECT_EQ(s.train.size(), 18u);
  std::vector<int> all = s.train;
  all.insert(all.end(), s.val.begin(), s.val.end());
  std::sort(all.begin(), all.end());
  for (int i = 0; i < 20; ++i) EXPECT_EQ(all[i], i);  // every flight once: disjoint, complete
  EXPECT_TRUE(std::is_sorted(s.train.begin(), s.train.end()));
}

TEST(Split, DeterministicFromSeedAndIndependentOfOrder) {
  const Dataset d = flights(30);
  const Split a = split_flights(d, {0.1, 7});
  const Split b = split_flights(d, {0.1, 7});
  EXPECT_EQ(a.val, b.val);
  EXPECT_EQ(a.train, b.train);

  Dataset reversed = d;
  std::reverse(reversed.flights.begin(), reversed.flights.end());
  EXPECT_EQ(ids(d, a.val), ids(reversed, split_flights(reversed, {0.1, 7}).val));

  // Another seed gives another split (these two seeds do, checked once; the split is a pure
  // function of seed and ids).
  EXPECT_NE(ids(d, a.val), ids(d, split_flights(d, {0.1, 8}).val));
}

TEST(Split, SmallDatasets) {
  EXPECT_TRUE(split_flights(flights(1)).val.empty());
  EXPECT_EQ(split_flights(flights(2)).val.size(), 1u);  // at least one validation flight
  EXPECT_EQ(split_flights(flights(2), {0.0, 0}).val.size(), 0u);
  EXPECT_EQ(split_flights(flights(4), {0.5, 0}).val.size(), 2u);
  EXPECT_EQ(split_flights(flights(3), {0.99, 0}).train.size(), 1u);  // never all
}

TEST(Split, SubsetCopiesTheFlights) {
  const Dataset d = flights(5);
  const Dataset s = subset(d, {3, 1});
  ASSERT_EQ(s.flights.size(), 2u);
  EXPECT_EQ(s.flights[0].id, "flight3");
  EXPECT_EQ(s.flights[1].id, "flight1");
}

TEST(Split, SubsetOfAnEmptyListIsEmpty) {
  const Dataset d = flights(3);
  EXPECT_TRUE(subset(d, {}).flights.empty());
  EXPECT_THROW(subset(d, {3}), Error);
}

TEST(Split, HeldOutFlightsRefusesAFractionThatHoldsOutNothing) {
  // One flight and val_fraction 0.2: nothing to validate on is a config error naming the key,
  // its value and the flight count, never the train flight validated on itself.
  try {
    held_out_flights(flights(1), {0.2, 0}, "/data/one");
    FAIL() << "expected a config error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::kConfig);
    EXPECT_EQ(std::string(e.what()),
              "/data/one: data.val_fraction 0.2 holds out no flight of its 1 flight (set "
              "data.val_fraction 0 to train without validation)");
  }
  // val_fraction 0: no validation, every flight trains.
  const Split none = held_out_flights(flights(3), {0.0, 0}, "d");
  EXPECT_TRUE(none.val.empty());
  EXPECT_EQ(none.train.size(), 3u);
  // Otherwise it is split_flights.
  const Split s = held_out_flights(flights(10), {0.2, 5}, "d");
  EXPECT_EQ(s.val, split_flights(flights(10), {0.2, 5}).val);
  EXPECT_EQ(s.val.size(), 2u);
}

TEST(Split, SelectSplitByName) {
  const Dataset d = flights(4);
  const SplitParams p{0.5, 3};
  const Split s = split_flights(d, p);
  EXPECT_EQ(select_split(d, "all", p, "d").flights.size(), 4u);
  ASSERT_EQ(select_split(d, "val", p, "d").flights.size(), 2u);
  EXPECT_EQ(select_split(d, "val", p, "d").flights[0].id, d.flights[std::size_t(s.val[0])].id);
  EXPECT_EQ(select_split(d, "train", p, "d").flights[1].id, d.flights[std::size_t(s.train[1])].id);
  EXPECT_THROW(select_split(d, "test", p, "d"), Error);
  EXPECT_THROW(select_split(flights(1), "val", {0.2, 0}, "d"), Error);
}

// A 10 fps flight with frames 0, 1, 2, 3, 5, 6, then frame 7 recorded 10 s later (a restart).
Flight sequence() {
  Flight f;
  f.id = "seq";
  f.fps = 10;
  const std::int64_t period = 100'000'000;
  for (int i : {0, 1, 2, 3, 5, 6}) {
    Frame fr;
    fr.index = i;
    fr.time_ns = 1'000'000'000 + i * period;
    f.frames.push_back(fr);
  }
  Frame late;
  late.index = 7;
  late.time_ns = 1'000'000'000 + 107 * period;
  f.frames.push_back(late);
  return f;
}

TEST(Pairs, ConsecutiveFramesOnly) {
  Dataset d;
  d.flights = {sequence(), sequence()};
  const std::vector<FramePair> p = index_pairs(d, {1});
  // Positions in frames: 0-1, 1-2, 2-3 (frames 3 -> 5 skip one, 6 -> 7 jumps 10 s), 4-5.
  const std::vector<FramePair> want = {{1, 0, 1}, {1, 1, 2}, {1, 2, 3}, {1, 4, 5}};
  EXPECT_EQ(p, want);
  EXPECT_EQ(index_pairs(d).size(), 8u);  // both flights

  // Allowing one dropped frame bridges 3 -> 5 but never the restart.
  const std::vector<FramePair> loose = index_pairs(d, {0}, {2});
  const std::vector<FramePair> want_loose = {{0, 0, 1}, {0, 1, 2}, {0, 2, 3}, {0, 3, 4}, {0, 4, 5}};
  EXPECT_EQ(loose, want_loose);
}

TEST(Clips, NeverSpanAGap) {
  Dataset d;
  d.flights = {sequence()};
  // Runs of neighbours: positions [0, 4), [4, 6), [6, 7).
  const std::vector<Clip> c3 = index_clips(d, {}, {3, 1, 1});
  const std::vector<Clip> want3 = {{0, 0, 3}, {0, 1, 3}};
  EXPECT_EQ(c3, want3);
  const std::vector<Clip> c2 = index_clips(d, {}, {2, 2, 1});
  const std::vector<Clip> want2 = {{0, 0, 2}, {0, 2, 2}, {0, 4, 2}};
  EXPECT_EQ(c2, want2);
  EXPECT_EQ(index_clips(d, {}, {1, 1, 1}).size(), 7u);
  EXPECT_TRUE(index_clips(d, {}, {5, 1, 1}).empty());
}

}  // namespace
}  // namespace airtrack::data
