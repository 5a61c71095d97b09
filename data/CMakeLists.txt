airtrack_library(airtrack_data DEPS airtrack_core)
add_subdirectory(synth)
