// The sidecar reader (data/sidecar.cpp: the generator's per-flight truth, JSON, read strictly).
// Invariant: a sidecar that reads writes out (to_json) a tree that reads back to the same tree.
#include "data/sidecar.hpp"
#include "fuzz/harness.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace airtrack;
  const auto file = fuzz::write_input("Sidecar/flight.json", data, size);
  fuzz::expect_clean([&] {
    const data::FlightTruth truth = data::read_sidecar(file);
    const Json tree = data::to_json(truth);
    if (fuzz::text(data::to_json(data::flight_truth_from_json(tree, "round trip"))) !=
        fuzz::text(tree))
      fuzz::broken("a sidecar does not read back");
  });
  return 0;
}
