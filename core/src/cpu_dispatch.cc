#include "cpu_dispatch.h"

#include <atomic>

namespace vo::internal {
namespace {

bool CpuHasAvx2() {
#if VO_HAVE_AVX2_DISPATCH
  return __builtin_cpu_supports("avx2");
#else
  return false;
#endif
}

std::atomic<bool>& Avx2Enabled() {
  static std::atomic<bool> enabled{CpuHasAvx2()};
  return enabled;
}

}  // namespace

bool UseAvx2() { return Avx2Enabled().load(std::memory_order_relaxed); }

void SetAvx2ForTesting(bool enabled) {
  Avx2Enabled().store(enabled && CpuHasAvx2(), std::memory_order_relaxed);
}

}  // namespace vo::internal
