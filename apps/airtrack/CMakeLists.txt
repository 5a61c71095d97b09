file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cpp)
add_executable(airtrack ${sources})
airtrack_target_setup(airtrack TORCH)
target_link_libraries(airtrack PRIVATE airtrack_jobs airtrack_export airtrack_train airtrack_recipe airtrack_pipeline airtrack_models airtrack_losses airtrack_synth airtrack_data airtrack_core CLI11::CLI11)
