// jemalloc's settings for the airtrack command and the benchmarks that time its networks, read
// by jemalloc at its start from this global (jemalloc's documented `malloc_conf`; the MALLOC_CONF
// environment variable still overrides): those of PyTorch's CPU performance guide.
// cmake/airtrack.cmake's airtrack_use_jemalloc adds this file and jemalloc when Debian's
// libjemalloc2 is there. What it gives on this CPU:
// docs/bench/pipeline.md. `airtrack train` then has idle pages given back after 5 s
// (core/runtime.hpp's return_idle_malloc_pages; docs/bench/malloc.md).
extern "C" {
extern const char* malloc_conf;
const char* malloc_conf =
    "oversize_threshold:1,background_thread:true,metadata_thp:auto,dirty_decay_ms:-1,"
    "muzzy_decay_ms:-1";
}
