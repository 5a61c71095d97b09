#include "recipe/align.hpp"

#include <string>

#include "core/error.hpp"

namespace airtrack::recipe {

void validate(const AlignConfig& c) {
  if (c.model.trunk.blocks.size() != 4)
    config_error("model.trunk.blocks: FlowNet needs 4 stages (output stride 32), got " +
                 std::to_string(c.model.trunk.blocks.size()));
  if (c.model.trunk.widths.size() != c.model.trunk.blocks.size())
    config_error("model.trunk.widths: expected " + std::to_string(c.model.trunk.blocks.size()) +
                 " values (one per stage), got " + std::to_string(c.model.trunk.widths.size()));
  if (c.model.trunk.in_channels != 2)
    config_error("model.trunk.in_channels: FlowNet takes 2 channels (I_t, I_{t-1}), got " +
                 std::to_string(c.model.trunk.in_channels));
  for (const char* k : {"patch_width", "patch_height"}) {
    const int v = std::string(k) == "patch_width" ? c.sample.patch_width : c.sample.patch_height;
    if (v % data::kAlignCell)
      config_error(std::string("sample.") + k + ": expected a multiple of " +
                   std::to_string(data::kAlignCell) + ", got " + std::to_string(v));
  }
}

}  // namespace airtrack::recipe
