/// @file dispatch.hpp
/// Run-time choice of the SIMD kernels. The library is built for the baseline of its target
/// (plain x86-64: SSE2); kernels that need AVX2 and FMA live in translation units of their own
/// (*_avx2.cpp, compiled with -mavx2 -mfma) and are called only when the CPU and the operating
/// system support them. The choice is made once, on first use, from the CPU's features and the
/// environment variable DENSEVO_KERNELS ("generic" forces the portable kernels; "auto", empty
/// or unset chooses from the CPU), and can be changed with setKernels().
///
/// A dispatched kernel is a Kernel<Fn>: a pair of function pointers, the generic one (may be
/// null when the caller's own scalar loop is the generic path) and the AVX2 one (null when the
/// AVX2 units are not built). See docs/architecture.md, "SIMD kernels", for how to add one.
#pragma once

#include <string>

namespace densevo {
namespace simd {

/// Which set of kernels runs.
enum class KernelSet {
  kGeneric,  ///< portable C++ (what the compiler makes of it for the build's -march)
  kAvx2Fma,  ///< the *_avx2.cpp kernels: AVX2 and FMA
};

/// "generic" or "avx2+fma".
const char* kernelSetName(KernelSet set);

/// Features of the CPU the process runs on, as far as the kernels care (all false off x86-64).
struct CpuFeatures {
  bool sse42 = false;
  bool popcnt = false;
  bool avx = false;   ///< CPU has AVX and the OS saves the AVX state (OSXSAVE, XCR0 bits 1-2)
  bool avx2 = false;  ///< CPU has AVX2 (meaningful with avx)
  bool fma = false;   ///< CPU has FMA3 (meaningful with avx)
  bool neon = false;  ///< aarch64 (Advanced SIMD is part of the architecture)
  /// Names of the features above that are present, space-separated ("sse4.2 popcnt avx avx2 fma").
  std::string names() const;
};

/// The CPU's features, detected once (cpuid and xgetbv on x86-64).
const CpuFeatures& cpuFeatures();

/// True when this build contains the AVX2 kernels (x86-64 with DENSEVO_SIMD=ON).
bool avx2Built();

/// The -march= value the library was built with (DENSEVO_MARCH; empty: the compiler's default).
const char* buildMarch();

/// The compiler that built the library, e.g. "GCC 12.2.0".
std::string buildCompiler();

/// True when the AVX2 kernels are built and this CPU and OS can run them.
bool avx2Usable();

/// The kernels in use: chosen on first call from DENSEVO_KERNELS and the CPU, or the last
/// setKernels(). Cheap (one relaxed atomic load after the first call).
KernelSet activeKernels();

/// Uses the given kernels from now on (call it before starting work: a computation already
/// running may mix both sets between its passes, each of which is correct on its own).
/// Throws std::invalid_argument for kAvx2Fma when avx2Usable() is false.
void setKernels(KernelSet set);

/// Parses "generic", "avx2+fma" or "auto" (the default choice: DENSEVO_KERNELS, then the CPU)
/// and applies it; throws std::invalid_argument naming the accepted values otherwise.
void setKernels(const std::string& name);

/// A kernel with a generic and an AVX2 implementation of the same signature Fn (a function
/// pointer type). Define one per kernel at namespace scope in the generic translation unit that
/// calls it, e.g.
///   const simd::Kernel<DownsampleDepthRowFn> kDownsampleDepthRow{nullptr, DENSEVO_AVX2_KERNEL(avx2::downsampleDepthRow)};
/// and call kDownsampleDepthRow.get() where it is needed (once per row or block, not per pixel).
template <class Fn>
struct Kernel {
  Fn generic;
  Fn avx2;
  /// The implementation for the active kernel set; the generic one (possibly null) when the
  /// AVX2 one is missing or not in use.
  Fn get() const { return (avx2 != nullptr && activeKernels() == KernelSet::kAvx2Fma) ? avx2 : generic; }
};

}  // namespace simd
}  // namespace densevo

/// DENSEVO_AVX2_KERNEL(f): &f when the AVX2 units are built (DENSEVO_SIMD_AVX2 is 1), else a
/// null pointer, so that a Kernel can name an AVX2 function that exists only in such builds.
#if defined(DENSEVO_SIMD_AVX2) && DENSEVO_SIMD_AVX2
#define DENSEVO_AVX2_KERNEL(f) (&(f))
#else
#define DENSEVO_AVX2_KERNEL(f) nullptr
#endif
