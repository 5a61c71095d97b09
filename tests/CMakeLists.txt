# One executable per test file: tests/<layer>/<name>_test.cpp links that layer's library.
file(GLOB core_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/core/*_test.cpp)
foreach(t ${core_tests})
  airtrack_test(${t} DEPS airtrack_core)
endforeach()

file(GLOB data_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/data/*_test.cpp)
foreach(t ${data_tests})
  airtrack_test(${t} DEPS airtrack_synth airtrack_data)
endforeach()

file(GLOB eval_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/eval/*_test.cpp)
foreach(t ${eval_tests})
  airtrack_test(${t} DEPS airtrack_eval)
endforeach()

# Tensor layers: tests/<layer>/*_test.cpp link that layer's library. The trainer tests also
# evaluate the runs they train (jobs/eval_detect.hpp, jobs/eval_classify.hpp).
set(tensor_layers models losses pipeline recipe train export jobs)
if(AIRTRACK_SANITIZE)
  set(tensor_layers models losses pipeline)  # the layers the sanitizer build has
  if(NOT AIRTRACK_SANITIZE_TENSOR_LAYERS)
    set(tensor_layers)
  endif()
endif()
foreach(layer ${tensor_layers})
  file(GLOB layer_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/*_test.cpp)
  set(deps airtrack_${layer})
  if(layer STREQUAL "train")
    list(APPEND deps airtrack_jobs)
  endif()
  foreach(t ${layer_tests})
    airtrack_test(${t} TORCH DEPS ${deps})
  endforeach()
endforeach()

if(AIRTRACK_SANITIZE)
  return()
endif()

# Tests of the command itself run build/airtrack as a subprocess.
file(GLOB app_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/apps/*_test.cpp)
foreach(t ${app_tests})
  airtrack_test(${t} DEPS airtrack_data airtrack_core)
  get_filename_component(name ${t} NAME_WE)
  add_dependencies(${name} airtrack)
endforeach()

# The layers of the README's architecture table hold: no include points up.
add_test(NAME layers COMMAND ${PROJECT_SOURCE_DIR}/scripts/check-layers)
