airtrack_library(airtrack_models TORCH DEPS airtrack_core)
# The CPU kernels split their loops with at::parallel_for, which in this LibTorch is OpenMP
# (ATen/Config.h: AT_PARALLEL_OPENMP): compiled without -fopenmp its pragma is ignored and every
# kernel runs on one thread. Only these files take the flag (the others keep the shared
# precompiled header); they join the libgomp that libtorch_cpu already runs.
find_package(OpenMP REQUIRED COMPONENTS CXX)
set_source_files_properties(batchnorm_cpu.cpp correlation.cpp cpu_kernels.cpp
  PROPERTIES COMPILE_OPTIONS "${OpenMP_CXX_FLAGS}" SKIP_PRECOMPILE_HEADERS ON)
target_link_libraries(airtrack_models PUBLIC ${OpenMP_CXX_LIBRARIES})
