// The AOT groundtruth.json reader (data/aot.cpp: a hand-written streaming pull parser).
// Invariants of a file that parses: every flight's frames are sorted by time, every box is
// finite, object ids are unique within a frame.
#include <cmath>
#include <set>

#include "data/aot.hpp"
#include "fuzz/harness.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace airtrack;
  const auto root = fuzz::scratch() / "part";
  const auto file = fuzz::write_input("part/ImageSets/groundtruth.json", data, size);
  fuzz::expect_clean([&] {
    data::ReaderConfig config;
    config.progress = false;
    const std::vector<data::Flight> flights = data::read_groundtruth(file, root, config);
    for (const data::Flight& f : flights) {
      for (std::size_t i = 1; i < f.frames.size(); ++i)
        if (f.frames[i].time_ns < f.frames[i - 1].time_ns) fuzz::broken("frames not sorted");
      for (const data::Frame& fr : f.frames) {
        std::set<std::string> ids;
        for (const data::Object& o : fr.objects) {
          if (!std::isfinite(o.box.x) || !std::isfinite(o.box.y) || !std::isfinite(o.box.w) ||
              !std::isfinite(o.box.h))
            fuzz::broken("a box that is not finite");
          if (!ids.insert(o.id).second) fuzz::broken("an object id twice in one frame");
        }
      }
    }
  });
  return 0;
}
