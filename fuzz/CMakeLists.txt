# Fuzz targets of the parsers of files users bring (libFuzzer, ASan, UBSan), built apart from the
# main build: clang, no LibTorch, only the sources the parsers need. `make fuzz` (top-level
# Makefile) configures it in build-fuzz/ and runs every target; fuzz/README.md says how.
cmake_minimum_required(VERSION 3.22)
project(airtrack_fuzz LANGUAGES CXX)
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "the fuzz targets need clang (libFuzzer): configure with "
                      "-DCMAKE_CXX_COMPILER=clang++")
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

find_package(OpenCV REQUIRED COMPONENTS core)
find_package(nlohmann_json REQUIRED)
find_package(spdlog REQUIRED)
find_package(Threads REQUIRED)

get_filename_component(root ${CMAKE_CURRENT_SOURCE_DIR}/.. ABSOLUTE)
# Every UB check is fatal, so a finding stops the run with its input saved.
set(sanitize -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)

# The parsers and what they need, instrumented for coverage (fuzzer-no-link).
add_library(airtrack_parsers STATIC
  ${root}/core/config.cpp
  ${root}/core/fs.cpp
  ${root}/core/progress.cpp
  ${root}/core/types.cpp
  ${root}/data/aot.cpp
  ${root}/data/dataset.cpp
  ${root}/data/hard_negative_bank.cpp
  ${root}/data/sidecar.cpp
  ${root}/export/manifest.cpp)
target_include_directories(airtrack_parsers PUBLIC ${root} ${OpenCV_INCLUDE_DIRS})
target_link_libraries(airtrack_parsers PUBLIC ${OpenCV_LIBS} nlohmann_json::nlohmann_json
                      spdlog::spdlog Threads::Threads)
target_compile_options(airtrack_parsers PUBLIC ${sanitize} -fsanitize=fuzzer-no-link)
# data/json_pull.hpp: a 7-byte read buffer, so that the refill paths are fuzzed too;
# data/hard_negative_bank.cpp: every record's CRC taken as valid, so that mutations reach the
# record decoder (a real CRC stops almost all of them first).
target_compile_definitions(airtrack_parsers PUBLIC AIRTRACK_FUZZ_SMALL_BUFFERS AIRTRACK_FUZZ_NO_CRC)
target_link_options(airtrack_parsers PUBLIC ${sanitize})

foreach(target groundtruth config bank sidecar manifest)
  add_executable(fuzz_${target} ${target}.cpp)
  target_link_libraries(fuzz_${target} PRIVATE airtrack_parsers)
  target_link_options(fuzz_${target} PRIVATE -fsanitize=fuzzer)
endforeach()
