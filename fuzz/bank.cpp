// The hard-negative bank reader (data/hard_negative_bank.cpp: a binary, CRC-checked, append-only
// file that is truncated at its first torn record on open, and upgraded from version 1).
// Invariants: once opened (truncated, upgraded), the file is a fixed point: opening it again
// leaves its bytes as they are, and read_bank sees as many entries as the bank.
#include <iterator>

#include "data/hard_negative_bank.hpp"
#include "fuzz/harness.hpp"

namespace {
std::string bytes_of(const std::filesystem::path& file) {
  std::ifstream in(file, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace airtrack;
  const auto file = fuzz::write_input("mined.bank", data, size);
  fuzz::expect_clean([&] {
    std::size_t entries = 0, marks = 0;
    {
      data::HardNegativeBank bank(file);
      entries = bank.size();
      marks = bank.marks();
    }
    const std::string opened = bytes_of(file);
    {
      data::HardNegativeBank again(file);
      if (again.size() != entries || again.marks() != marks)
        fuzz::broken("a bank reopened holds other entries");
    }
    if (bytes_of(file) != opened) fuzz::broken("reopening a bank changed its file");
    if (data::read_bank(file).size() != entries) fuzz::broken("read_bank differs from the bank");
  });
  return 0;
}
