/* chainsym kernel support: shared by the generated per-law kernels and the driver. */
#ifndef CHAINSYM_KERNEL_COMMON_H
#define CHAINSYM_KERNEL_COMMON_H
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

typedef long long cs_int;

/* the agent loops may be vectorised across agents (each agent's arithmetic is unchanged) */
#define CS_PRAGMA(x) _Pragma(#x)
#ifdef _OPENMP
#define CS_SIMD _Pragma("omp simd")
#define CS_SIMD_CLAUSE(c) CS_PRAGMA(omp simd c)
#else
#define CS_SIMD
#define CS_SIMD_CLAUSE(c)
#endif

/* CasADi's sign: -1, 1, or x itself for 0 and NaN */
static inline double cs_sign(double x) { return x < 0 ? -1. : (x > 0 ? 1. : x); }
#define cs_fmin fmin
#define cs_fmax fmax

/* non-finite test on the bits, so that it survives -ffast-math (-ffinite-math-only) */
static inline int cs_nonfinite(double x) {
  uint64_t u;
  memcpy(&u, &x, sizeof u);
  return (u & 0x7ff0000000000000ULL) == 0x7ff0000000000000ULL;
}
#endif
