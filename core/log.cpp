#include "core/log.hpp"

#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>

#include "core/error.hpp"

namespace airtrack {

void init_logging(const std::string& level) {
  const auto lvl = spdlog::level::from_str(level);
  // from_str maps anything unknown to "off"; only the literal "off" may mean that.
  if (lvl == spdlog::level::off && level != "off")
    usage_error("--log-level " + level + ": expected trace, debug, info, warn, error or off");
  spdlog::drop("airtrack");
  auto logger = spdlog::stderr_color_mt("airtrack");
  logger->set_pattern("%Y-%m-%d %H:%M:%S.%e %^%-5l%$ %v");
  logger->set_level(lvl);
  spdlog::set_default_logger(logger);
}

void add_log_file(const std::filesystem::path& file) {
  auto sink = std::make_shared<spdlog::sinks::basic_file_sink_mt>(file.string());
  sink->set_pattern("%Y-%m-%d %H:%M:%S.%e %-5l %v");
  spdlog::default_logger()->sinks().push_back(sink);
}

}  // namespace airtrack
