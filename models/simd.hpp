#pragma once
// What the CPU kernels of models/ share: AIRTRACK_CLONES compiles a function once per x86 level
// (AVX-512, AVX2, baseline) and picks one at load time, so a portable binary still runs its
// loops at this CPU's vector width (GCC on x86-64; elsewhere, and under the sanitizers, one
// plain version). GCC clones no templates: clone thin overloads that call always-inline code.

#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && \
    !defined(__SANITIZE_ADDRESS__)
#define AIRTRACK_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define AIRTRACK_CLONES
#endif

#if defined(__GNUC__)
#define AIRTRACK_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define AIRTRACK_ALWAYS_INLINE inline
#endif
