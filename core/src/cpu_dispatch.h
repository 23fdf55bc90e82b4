#ifndef VO_CORE_SRC_CPU_DISPATCH_H_
#define VO_CORE_SRC_CPU_DISPATCH_H_

// VO_AVX2_CLONE before a hot function compiles it twice, for AVX2 and for the
// baseline x86-64, and the loader picks the one the CPU runs (an ifunc). The
// build itself stays at the baseline (no -march=native).
//
// Results must not depend on the machine, and they do not: integer loops are
// exact, and the "avx2" target has no FMA, so float code keeps every rounding
// of the baseline (GCC and Clang reorder float sums only under -ffast-math).
// Never add "fma" or an "arch=x86-64-v3" clone here: contracted a * b + c
// rounds once instead of twice and the poses would differ by machine.
#if defined(__x86_64__) && defined(__ELF__) && (defined(__GNUC__) || defined(__clang__))
#define VO_AVX2_CLONE __attribute__((target_clones("avx2", "default")))
#else
#define VO_AVX2_CLONE
#endif

#endif  // VO_CORE_SRC_CPU_DISPATCH_H_
