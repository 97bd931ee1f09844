#include "densevo/simd/dispatch.hpp"

#include <atomic>
#include <cstdlib>
#include <stdexcept>

#if defined(__x86_64__) || defined(_M_X64)
#define DENSEVO_X86_64 1
#if defined(_MSC_VER) && !defined(__clang__)
#include <intrin.h>
#else
#include <cpuid.h>
#endif
#else
#define DENSEVO_X86_64 0
#endif

namespace densevo {
namespace simd {

namespace {

#if DENSEVO_X86_64
/// cpuid(leaf, subleaf) -> {eax, ebx, ecx, edx}; all zero when the leaf is not supported.
void cpuid(unsigned leaf, unsigned subleaf, unsigned r[4]) {
  r[0] = r[1] = r[2] = r[3] = 0;
#if defined(_MSC_VER) && !defined(__clang__)
  int max[4], v[4];
  __cpuid(max, static_cast<int>(leaf & 0x80000000u));
  if (static_cast<unsigned>(max[0]) < leaf) return;
  __cpuidex(v, static_cast<int>(leaf), static_cast<int>(subleaf));
  for (int k = 0; k < 4; ++k) r[k] = static_cast<unsigned>(v[k]);
#else
  if (__get_cpuid_max(leaf & 0x80000000u, nullptr) < leaf) return;
  __cpuid_count(leaf, subleaf, r[0], r[1], r[2], r[3]);
#endif
}

/// XCR0, the register of the state components the OS saves on a context switch. Call only when
/// CPUID reports OSXSAVE.
unsigned long long xcr0() {
#if defined(_MSC_VER) && !defined(__clang__)
  return _xgetbv(0);
#else
  unsigned eax = 0, edx = 0;
  __asm__ volatile("xgetbv" : "=a"(eax), "=d"(edx) : "c"(0));
  return (static_cast<unsigned long long>(edx) << 32) | eax;
#endif
}
#endif

CpuFeatures detect() {
  CpuFeatures f;
#if DENSEVO_X86_64
  unsigned l1[4], l7[4];
  cpuid(1, 0, l1);
  cpuid(7, 0, l7);
  const unsigned ecx1 = l1[2];
  f.sse42 = (ecx1 >> 20) & 1u;
  f.popcnt = (ecx1 >> 23) & 1u;
  const bool osxsave = (ecx1 >> 27) & 1u;
  const bool cpu_avx = (ecx1 >> 28) & 1u;
  // The OS must save the SSE (bit 1) and AVX (bit 2) state, or AVX instructions fault.
  const bool os_avx = osxsave && (xcr0() & 0x6u) == 0x6u;
  f.avx = cpu_avx && os_avx;
  f.avx2 = f.avx && ((l7[1] >> 5) & 1u);
  f.fma = f.avx && ((ecx1 >> 12) & 1u);
#elif defined(__aarch64__) || defined(_M_ARM64)
  f.neon = true;
#endif
  return f;
}

/// -1: not chosen yet; otherwise a KernelSet.
std::atomic<int> g_active{-1};

KernelSet automaticChoice() {
  const char* env = std::getenv("DENSEVO_KERNELS");
  const std::string want = env ? env : "";
  if (want == "generic") return KernelSet::kGeneric;
  // "auto", empty, and anything else (the library does not fail on a misspelt variable; the
  // choice made is visible in build_info()).
  return avx2Usable() ? KernelSet::kAvx2Fma : KernelSet::kGeneric;
}

}  // namespace

const char* kernelSetName(KernelSet set) { return set == KernelSet::kAvx2Fma ? "avx2+fma" : "generic"; }

std::string CpuFeatures::names() const {
  std::string s;
  auto add = [&s](bool on, const char* name) {
    if (!on) return;
    if (!s.empty()) s += ' ';
    s += name;
  };
  add(sse42, "sse4.2");
  add(popcnt, "popcnt");
  add(avx, "avx");
  add(avx2, "avx2");
  add(fma, "fma");
  add(neon, "neon");
  return s;
}

const CpuFeatures& cpuFeatures() {
  static const CpuFeatures features = detect();
  return features;
}

bool avx2Built() {
#if defined(DENSEVO_SIMD_AVX2) && DENSEVO_SIMD_AVX2
  return true;
#else
  return false;
#endif
}

const char* buildMarch() {
#ifdef DENSEVO_BUILD_MARCH
  return DENSEVO_BUILD_MARCH;
#else
  return "";
#endif
}

std::string buildCompiler() {
#if defined(__clang__)
  return std::string("Clang ") + __clang_version__;
#elif defined(__GNUC__)
  return std::string("GCC ") + __VERSION__;
#elif defined(_MSC_VER)
  return "MSVC " + std::to_string(_MSC_VER);
#else
  return "unknown";
#endif
}

bool avx2Usable() {
  const CpuFeatures& f = cpuFeatures();
  return avx2Built() && f.avx && f.avx2 && f.fma;
}

KernelSet activeKernels() {
  int v = g_active.load(std::memory_order_relaxed);
  if (v < 0) {
    // Concurrent first calls compute the same value.
    v = static_cast<int>(automaticChoice());
    int expected = -1;
    g_active.compare_exchange_strong(expected, v, std::memory_order_relaxed);
    v = g_active.load(std::memory_order_relaxed);
  }
  return static_cast<KernelSet>(v);
}

void setKernels(KernelSet set) {
  if (set == KernelSet::kAvx2Fma && !avx2Usable())
    throw std::invalid_argument(std::string("kernels: avx2+fma is not available (") +
                                (avx2Built() ? "this CPU lacks AVX2/FMA or the OS does not enable AVX"
                                             : "this build has no AVX2 kernels") +
                                ")");
  g_active.store(static_cast<int>(set), std::memory_order_relaxed);
}

void setKernels(const std::string& name) {
  if (name == "generic") {
    setKernels(KernelSet::kGeneric);
  } else if (name == "avx2+fma") {
    setKernels(KernelSet::kAvx2Fma);
  } else if (name == "auto") {
    g_active.store(static_cast<int>(automaticChoice()), std::memory_order_relaxed);
  } else {
    throw std::invalid_argument("kernels: expected 'generic', 'avx2+fma' or 'auto', got '" + name + "'");
  }
}

}  // namespace simd
}  // namespace densevo
