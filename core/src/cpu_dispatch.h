#ifndef VO_CORE_SRC_CPU_DISPATCH_H_
#define VO_CORE_SRC_CPU_DISPATCH_H_

// The build stays at baseline x86-64 (no -march=native), so a hot loop that
// gains from wider vectors is compiled a second time for AVX2 (VO_TARGET_AVX2)
// and chosen at run time when the CPU has it.
//
// Results must not depend on the machine, so only loops of exact integer
// arithmetic (and single float operations, each rounded once in either
// version) are dispatched; stereo_matcher_test compares the bits of both.
// Float loops stay at baseline, and "fma" (or x86-64-v3) never joins the
// target: a contracted a * b + c rounds once, not twice.

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define VO_HAVE_AVX2_DISPATCH 1
#define VO_TARGET_AVX2 [[gnu::target("avx2")]]
#else
#define VO_HAVE_AVX2_DISPATCH 0
#define VO_TARGET_AVX2
#endif

namespace vo::internal {

// True when the CPU runs AVX2 and SetAvx2ForTesting(false) has not been called.
bool UseAvx2();

// Tests only: false makes every dispatched loop take its baseline version.
void SetAvx2ForTesting(bool enabled);

}  // namespace vo::internal

#endif  // VO_CORE_SRC_CPU_DISPATCH_H_
