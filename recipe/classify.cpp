#include "recipe/classify.hpp"

#include <string>

#include "core/error.hpp"

namespace airtrack::recipe {

void validate(const ClassifyConfig& c) {
  if (c.frames != 1 && c.frames != 2)
    config_error("frames: expected 1 (I_t) or 2 (I_t, aligned I_{t-1}), got " +
                 std::to_string(c.frames));
  if (c.model.trunk.in_channels != c.frames)
    config_error(std::string("model.trunk.in_channels: must equal frames (") +
                 (c.frames == 2 ? "2 channels: I_t, aligned I_{t-1}" : "1 channel: I_t") +
                 "), got " + std::to_string(c.model.trunk.in_channels));
  if (c.model.trunk.blocks.empty() || c.model.trunk.blocks.size() != c.model.trunk.widths.size())
    config_error("model.trunk: blocks and widths must have one entry per stage, got " +
                 std::to_string(c.model.trunk.blocks.size()) + " and " +
                 std::to_string(c.model.trunk.widths.size()));
}

}  // namespace airtrack::recipe
