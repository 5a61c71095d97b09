#include "recipe/detect.hpp"

#include <string>

#include "core/error.hpp"
#include "models/hrnet.hpp"

namespace airtrack::recipe {

void validate(const DetectConfig& c) {
  data::validate(c.crops);
  eval::validate(c.mining.match);
  eval::validate(c.validation.metrics.match);
  models::hrnet_stages(c.model.backbone, "model.backbone");
  if (c.model.backbone.in_channels != 2)
    config_error(
        "model.backbone.in_channels: the detector takes 2 channels (I_t, warped "
        "I_{t-1}), got " +
        std::to_string(c.model.backbone.in_channels));
  if (c.targets.stride != models::DetectorImpl::kStride)
    config_error("targets.stride: must equal the detector's output stride " +
                 std::to_string(models::DetectorImpl::kStride) + ", got " +
                 std::to_string(c.targets.stride));
  if (c.alignment.mode == "flownet" && c.alignment.checkpoint.empty())
    config_error("alignment.checkpoint: mode \"flownet\" needs a `train align` checkpoint");
}

}  // namespace airtrack::recipe
