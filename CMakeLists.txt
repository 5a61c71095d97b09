cmake_minimum_required(VERSION 3.22)
project(airtrack VERSION 0.1.0 LANGUAGES CXX)

# Release by default: a Debug LibTorch training loop is unusably slow.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})

option(AIRTRACK_BUILD_TESTS "Build the GoogleTest suite" ON)
# `make test-asan`: our code with AddressSanitizer + UndefinedBehaviorSanitizer (LibTorch and
# OpenCV stay uninstrumented), only the layers up to pipeline and their tests.
option(AIRTRACK_SANITIZE "Build with ASan + UBSan: the layers core..pipeline and their tests" OFF)
# OFF: only core, data and eval and their tests (no LibTorch-heavy translation units; CI's subset).
option(AIRTRACK_SANITIZE_TENSOR_LAYERS "The sanitizer build includes models, losses, pipeline" ON)
if(AIRTRACK_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer -g1)
  add_link_options(-fsanitize=address,undefined)
endif()

# ccache for rebuilds; the sloppiness settings let it cache translation units that use the
# precompiled LibTorch header.
find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CMAKE_COMMAND} -E env
      CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime
      ${CCACHE_PROGRAM})
endif()

find_package(Torch REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs video videoio calib3d dnn)
find_package(Eigen3 REQUIRED NO_MODULE)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(spdlog REQUIRED)
find_package(Threads REQUIRED)
# ONNX files are written as ModelProto with the onnx library (targets onnx, onnx_proto).
find_package(ONNX REQUIRED)

include(cmake/airtrack.cmake)

# Layers, lowest first; a layer links only the layers below it (STYLE.md, "Layers").
add_subdirectory(core)
add_subdirectory(data)
add_subdirectory(eval)
if(NOT AIRTRACK_SANITIZE OR AIRTRACK_SANITIZE_TENSOR_LAYERS)
  add_subdirectory(models)
  add_subdirectory(losses)
  add_subdirectory(pipeline)
endif()
if(NOT AIRTRACK_SANITIZE)
  add_subdirectory(recipe)
  add_subdirectory(train)
  add_subdirectory(export)
  add_subdirectory(jobs)
  add_subdirectory(apps/airtrack)
  add_subdirectory(bench)
endif()

if(AIRTRACK_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  add_subdirectory(tests)
endif()
