# Helpers shared by the layer CMakeLists.

# The third-party dependencies, linked by every airtrack target so that all of them compile
# with identical flags and can share precompiled headers.
add_library(airtrack_thirdparty INTERFACE)
target_link_libraries(airtrack_thirdparty INTERFACE
  ${TORCH_LIBRARIES} ${OpenCV_LIBS} Eigen3::Eigen nlohmann_json::nlohmann_json spdlog::spdlog
  Threads::Threads)

# Two precompiled headers, each built once: `pch.hpp` (json, OpenCV, spdlog, std) for every
# target, `pch_torch.hpp` (+ LibTorch, ~15 s a translation unit without it) for the tensor layers.
add_library(airtrack_pch STATIC ${PROJECT_SOURCE_DIR}/cmake/pch.cpp)
target_link_libraries(airtrack_pch PUBLIC airtrack_thirdparty)
target_include_directories(airtrack_pch PUBLIC ${PROJECT_SOURCE_DIR})
target_precompile_headers(airtrack_pch PRIVATE ${PROJECT_SOURCE_DIR}/cmake/pch.hpp)

function(airtrack_target_setup target)
  cmake_parse_arguments(ARG "TORCH" "" "" ${ARGN})
  target_include_directories(${target} PUBLIC ${PROJECT_SOURCE_DIR})
  target_link_libraries(${target} PUBLIC airtrack_thirdparty)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wno-unused-parameter)
  if(ARG_TORCH)
    if(NOT TARGET airtrack_pch_torch)
      add_library(airtrack_pch_torch STATIC ${PROJECT_SOURCE_DIR}/cmake/pch.cpp)
      target_link_libraries(airtrack_pch_torch PUBLIC airtrack_thirdparty)
      target_include_directories(airtrack_pch_torch PUBLIC ${PROJECT_SOURCE_DIR})
      target_precompile_headers(airtrack_pch_torch PRIVATE ${PROJECT_SOURCE_DIR}/cmake/pch_torch.hpp)
    endif()
    target_precompile_headers(${target} REUSE_FROM airtrack_pch_torch)
  else()
    target_precompile_headers(${target} REUSE_FROM airtrack_pch)
  endif()
endfunction()

# airtrack_library(<name> [TORCH] DEPS <targets...>): a static library from every .cpp in the calling
# folder. Sources are globbed so a new file needs no CMake edit; CONFIGURE_DEPENDS re-runs the
# glob on each build.
function(airtrack_library name)
  cmake_parse_arguments(ARG "TORCH" "" "DEPS" ${ARGN})
  file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
  add_library(${name} STATIC ${sources})
  if(ARG_TORCH)
    airtrack_target_setup(${name} TORCH)
  else()
    airtrack_target_setup(${name})
  endif()
  target_link_libraries(${name} PUBLIC ${ARG_DEPS})
endfunction()

# airtrack_test(<file.cpp> [TORCH] DEPS <targets...>): one GoogleTest executable per test file, named
# after the file, registered with CTest.
function(airtrack_test file)
  cmake_parse_arguments(ARG "TORCH" "" "DEPS" ${ARGN})
  get_filename_component(name ${file} NAME_WE)
  add_executable(${name} ${file})
  if(ARG_TORCH)
    airtrack_target_setup(${name} TORCH)
  else()
    airtrack_target_setup(${name})
  endif()
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  gtest_discover_tests(${name} WORKING_DIRECTORY ${PROJECT_SOURCE_DIR} TEST_PREFIX "${name}."
                       PROPERTIES ENVIRONMENT "AIRTRACK_BIN=${CMAKE_BINARY_DIR}/airtrack"
                       DISCOVERY_TIMEOUT 60)
endfunction()

# airtrack_use_jemalloc(<target>): jemalloc (Debian libjemalloc2) as the executable's malloc,
# tuned by apps/jemalloc_conf.cpp (OpenCV's buffers, the loaders', oneDNN's scratch buffers;
# tensors go through core/runtime.cpp's caching allocator either way). The airtrack command and
# the benchmarks that time its networks use it, so that they measure what the command runs.
option(AIRTRACK_JEMALLOC "Link jemalloc (Debian libjemalloc2) into the airtrack command and benchmarks" ON)
function(airtrack_use_jemalloc target)
  if(NOT AIRTRACK_JEMALLOC)
    return()
  endif()
  find_library(AIRTRACK_JEMALLOC_LIBRARY NAMES jemalloc libjemalloc.so.2)
  if(AIRTRACK_JEMALLOC_LIBRARY)
    target_sources(${target} PRIVATE ${PROJECT_SOURCE_DIR}/apps/jemalloc_conf.cpp)
    target_link_libraries(${target} PRIVATE ${AIRTRACK_JEMALLOC_LIBRARY})
  else()
    message(WARNING "jemalloc not found (apt-get install libjemalloc2): ${target} uses glibc malloc")
  endif()
endfunction()
