// Which vector kernels this CPU runs: eight lanes where it has AVX-512 (F, DQ, VL; with AVX2
// and BMI2), four where it has AVX2 and BMI2 (as every AVX2 CPU has), none without.
// OCTOFUSE_TRACE=avx2 or =scalar takes the narrower ones (the tests check that every kind
// gives OctoMap's bytes). Read once per process.
#pragma once

#include <cstdlib>
#include <string>

namespace octofuse {

enum class VectorKernels { kScalar, kAvx2, kAvx512 };

// The code between these is compiled for the AVX-512 kernels (F, DQ, VL; with AVX2), to run
// only where vectorKernels() says so. (GCC 12's own AVX-512 headers warn of their
// undefined-vector idiom: those warnings are off in between.)
#define OCTOFUSE_AVX512_BEGIN                                         \
  _Pragma("GCC push_options")                                         \
  _Pragma("GCC target(\"avx512f,avx512dq,avx512vl,avx2\")")            \
  _Pragma("GCC diagnostic push")                                      \
  _Pragma("GCC diagnostic ignored \"-Wmaybe-uninitialized\"")          \
  _Pragma("GCC diagnostic ignored \"-Wuninitialized\"")
#define OCTOFUSE_AVX512_END _Pragma("GCC diagnostic pop") _Pragma("GCC pop_options")

inline VectorKernels vectorKernels() {
#if defined(__x86_64__) && defined(__GNUC__)
  static const VectorKernels kernels = [] {
    const char* asked = std::getenv("OCTOFUSE_TRACE");
    const std::string want = asked ? asked : "";
    if (want == "scalar" || !__builtin_cpu_supports("avx2") || !__builtin_cpu_supports("bmi2"))
      return VectorKernels::kScalar;
    if (want == "avx2" || !__builtin_cpu_supports("avx512f") ||
        !__builtin_cpu_supports("avx512dq") || !__builtin_cpu_supports("avx512vl"))
      return VectorKernels::kAvx2;
    return VectorKernels::kAvx512;
  }();
  return kernels;
#else
  return VectorKernels::kScalar;
#endif
}

}  // namespace octofuse
