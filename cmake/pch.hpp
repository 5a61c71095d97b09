// Precompiled for every airtrack target: stable, moderately heavy third-party headers. LibTorch
// is deliberately not here: a PCH with torch/torch.h is ~700 MB and loading it costs more than
// it saves in translation units that do not use torch (measured: 11 s vs 3 s user time for
// core/types.cpp). Torch layers get their own header (pch_torch.hpp).
#pragma once
#include <spdlog/spdlog.h>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>
