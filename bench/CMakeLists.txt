# Benchmarks; each target is named after its component (generator_*, reader_*).
add_executable(generator_bench generator_bench.cpp)
airtrack_target_setup(generator_bench)
target_link_libraries(generator_bench PRIVATE airtrack_synth airtrack_data airtrack_core)
set_target_properties(generator_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)

add_executable(detector_bench detector_bench.cpp)
airtrack_target_setup(detector_bench TORCH)
target_link_libraries(detector_bench PRIVATE airtrack_losses airtrack_models airtrack_core)
set_target_properties(detector_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)

add_executable(export_bench export_bench.cpp)
airtrack_target_setup(export_bench TORCH)
target_link_libraries(export_bench PRIVATE airtrack_export airtrack_models airtrack_core)
set_target_properties(export_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)

add_executable(inference_bench inference_bench.cpp)
airtrack_target_setup(inference_bench TORCH)
target_link_libraries(inference_bench PRIVATE airtrack_export airtrack_models airtrack_core)
set_target_properties(inference_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)

add_executable(flownet_bench flownet_bench.cpp)
airtrack_target_setup(flownet_bench TORCH)
target_link_libraries(flownet_bench PRIVATE airtrack_models airtrack_core)
set_target_properties(flownet_bench PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bench)
