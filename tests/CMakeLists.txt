# One executable per test file: tests/<layer>/<name>_test.cpp links that layer's library.
file(GLOB core_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/core/*_test.cpp)
foreach(t ${core_tests})
  airtrack_test(${t} DEPS airtrack_core)
endforeach()

file(GLOB data_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/data/*_test.cpp)
foreach(t ${data_tests})
  airtrack_test(${t} DEPS airtrack_data)
endforeach()

file(GLOB eval_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/eval/*_test.cpp)
foreach(t ${eval_tests})
  airtrack_test(${t} DEPS airtrack_eval)
endforeach()

# Tensor layers: tests/<layer>/*_test.cpp link that layer's library.
foreach(layer models losses train pipeline export)
  file(GLOB layer_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${layer}/*_test.cpp)
  foreach(t ${layer_tests})
    airtrack_test(${t} TORCH DEPS airtrack_${layer})
  endforeach()
endforeach()

# Tests of the command itself run build/airtrack as a subprocess.
file(GLOB app_tests CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/apps/*_test.cpp)
foreach(t ${app_tests})
  airtrack_test(${t} DEPS airtrack_core)
  get_filename_component(name ${t} NAME_WE)
  add_dependencies(${name} airtrack)
endforeach()
