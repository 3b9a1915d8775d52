// The one vector idiom of the CPU kernels (kernels/*.cc): GCC's vector extension, 16 float lanes (VecF) and
// their int32 / uint32 / bf16 companions, compiled for the machine's width by target_clones (one zmm with
// AVX-512, two ymm with AVX2, four xmm otherwise). The few operations GCC's vectors lack (gathers, masks,
// an explicit FMA, MINPS / MAXPS) are wrappers at the end, for AVX-512 code only. Scalar loops that GCC
// vectorises by itself use the same clones; RAYFUSION_SCALAR_LOOP compiles a loop without the vectoriser
// (the scalar path tests force, kernel_path.h).
#pragma once

#include <cstdint>
#include <type_traits>

#include "models/kernels/scalar_math.h"

// A kernel loop compiled three times (AVX-512, AVX2, baseline x86-64) and picked at load time for the CPU
// at hand, so that it vectorises to the machine's width without building the project for one CPU.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define RAYFUSION_CPU_CLONES __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define RAYFUSION_CPU_CLONES
#endif

// A loop compiled one element at a time (no loop or SLP vectoriser), for the scalar path.
#if defined(__GNUC__) && !defined(__clang__)
#define RAYFUSION_SCALAR_LOOP __attribute__((optimize("no-tree-vectorize", "no-tree-slp-vectorize")))
#else
#define RAYFUSION_SCALAR_LOOP
#endif

// Code for AVX-512 only (its gathers), called where vec::CpuHasAvx512() holds.
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define RAYFUSION_HAVE_AVX512 1
#define RAYFUSION_AVX512 __attribute__((target("avx512f")))
#else
#define RAYFUSION_HAVE_AVX512 0
#define RAYFUSION_AVX512
#endif

// GCC notes once per file that a 16-lane type passed by value has a target-dependent ABI; the kernels pass
// them only between functions inlined into one clone, so the note stays off for the including kernel file.
#pragma GCC diagnostic ignored "-Wpsabi"

namespace rayfusion {
namespace kernels {
namespace vec {

constexpr int64_t kLanes = 16;
typedef float VecF __attribute__((vector_size(kLanes * sizeof(float))));
typedef int32_t VecI __attribute__((vector_size(kLanes * sizeof(int32_t))));
typedef uint32_t VecU32 __attribute__((vector_size(kLanes * sizeof(uint32_t))));
typedef uint16_t VecU16 __attribute__((vector_size(kLanes * sizeof(uint16_t))));
// Half vectors (8 lanes), for loads and stores of 8 consecutive channels.
typedef float VecF8 __attribute__((vector_size(8 * sizeof(float))));
typedef uint32_t VecU32x8 __attribute__((vector_size(8 * sizeof(uint32_t))));
typedef uint16_t VecU16x8 __attribute__((vector_size(8 * sizeof(uint16_t))));

// ExpNonPositive on every lane (same constants, same result per lane as math::ExpNonPositive).
inline __attribute__((always_inline)) VecF ExpNonPositive(VecF x) {
  const VecF lowest = VecF{} - 87.0f;
  VecF n;
  const VecF p = math::ExpReduced(x < lowest ? lowest : x, n);
  const VecI bits = (__builtin_convertvector(n, VecI) + 127) << 23;
  return p * __builtin_bit_cast(VecF, bits);
}

// A vector of bf16 values (raw bits, VU16) as floats (VF), and floats as bf16: round to nearest even, NaN
// to the canonical quiet NaN (as math::Bf16Of). For either lane count; VU32 is the matching uint32_t vector.
template <typename VF, typename VU32, typename VU16>
inline __attribute__((always_inline)) VF WidenBf16(VU16 h) {
  return __builtin_bit_cast(VF, __builtin_convertvector(h, VU32) << 16);
}
template <typename VU32, typename VU16, typename VF>
inline __attribute__((always_inline)) VU16 NarrowToBf16(VF x) {
  const VU32 bits = math::RoundedBf16Bits(__builtin_bit_cast(VU32, x));
  return __builtin_convertvector(x == x ? bits : VU32{} + 0x7FC0u, VU16);
}

// The uint32_t and uint16_t vectors with the lane count of the float vector VF (VecF or VecF8).
template <typename VF>
struct LanesOf;
template <>
struct LanesOf<VecF> {
  using U32 = VecU32;
  using U16 = VecU16;
};
template <>
struct LanesOf<VecF8> {
  using U32 = VecU32x8;
  using U16 = VecU16x8;
};

// VF's lane count of consecutive floats or bf16 values (raw bits, T = uint16_t) as floats, and floats
// stored as either (unaligned).
template <typename VF, typename T>
inline __attribute__((always_inline)) VF LoadLanes(const T* p) {
  static_assert(std::is_same_v<T, float> || std::is_same_v<T, uint16_t>, "floats or bf16 bits");
  if constexpr (std::is_same_v<T, float>) {
    VF x;
    __builtin_memcpy(&x, p, sizeof(x));
    return x;
  } else {
    typename LanesOf<VF>::U16 h;
    __builtin_memcpy(&h, p, sizeof(h));
    return WidenBf16<VF, typename LanesOf<VF>::U32>(h);
  }
}
template <typename VF, typename T>
inline __attribute__((always_inline)) void StoreLanes(VF x, T* p) {
  static_assert(std::is_same_v<T, float> || std::is_same_v<T, uint16_t>, "floats or bf16 bits");
  if constexpr (std::is_same_v<T, float>) {
    __builtin_memcpy(p, &x, sizeof(x));
  } else {
    const typename LanesOf<VF>::U16 h = NarrowToBf16<typename LanesOf<VF>::U32, typename LanesOf<VF>::U16>(x);
    __builtin_memcpy(p, &h, sizeof(h));
  }
}

// kLanes (LoadVec, StoreVec) or 8 (LoadHalfVec, StoreHalfVec: 8 consecutive channels) floats or bf16 values.
template <typename T>
inline __attribute__((always_inline)) VecF LoadVec(const T* p) { return LoadLanes<VecF>(p); }
template <typename T>
inline __attribute__((always_inline)) void StoreVec(VecF x, T* p) { StoreLanes(x, p); }
template <typename T>
inline __attribute__((always_inline)) VecF8 LoadHalfVec(const T* p) { return LoadLanes<VecF8>(p); }
template <typename T>
inline __attribute__((always_inline)) void StoreHalfVec(VecF8 x, T* p) { StoreLanes(x, p); }

// Whether this CPU runs the RAYFUSION_AVX512 functions.
inline bool CpuHasAvx512() {
#if RAYFUSION_HAVE_AVX512
  static const bool has = __builtin_cpu_supports("avx512f");
  return has;
#else
  return false;
#endif
}

#if RAYFUSION_HAVE_AVX512
// AVX-512 operations GCC's vectors lack, on VecF / VecI (for RAYFUSION_AVX512 functions; the names say
// which instruction). A lane mask (Mask) is a __mmask16: bit l for lane l. (The all-lanes forms are the
// masked intrinsics with every lane set: GCC 12 warns of the unmasked ones' undefined pass-through.)
typedef __mmask16 Mask;
constexpr Mask kAllLanes = 0xFFFF;
#define RAYFUSION_AVX512_INLINE __attribute__((target("avx512f"), always_inline)) inline
RAYFUSION_AVX512_INLINE VecF Gather(const float* base, VecI index) {  // base[index[l]] (VGATHERDPS)
  return _mm512_mask_i32gather_ps(_mm512_setzero_ps(), kAllLanes, (__m512i)index, base, 4);
}
RAYFUSION_AVX512_INLINE VecF Fmadd(VecF a, VecF b, VecF c) { return _mm512_fmadd_ps(a, b, c); }  // a b + c, one rounding
// MAXPS / MINPS: the second operand where either is NaN.
RAYFUSION_AVX512_INLINE VecF Max(VecF a, VecF b) { return _mm512_mask_max_ps(a, kAllLanes, a, b); }
RAYFUSION_AVX512_INLINE VecF Min(VecF a, VecF b) { return _mm512_mask_min_ps(a, kAllLanes, a, b); }
RAYFUSION_AVX512_INLINE VecI Min(VecI a, VecI b) {
  return (VecI)_mm512_mask_min_epi32((__m512i)a, kAllLanes, (__m512i)a, (__m512i)b);
}
RAYFUSION_AVX512_INLINE VecI TruncToInt(VecF a) {  // towards zero (VCVTTPS2DQ)
  return (VecI)_mm512_mask_cvttps_epi32((__m512i)a, kAllLanes, a);
}
RAYFUSION_AVX512_INLINE VecF ToFloat(VecI a) { return _mm512_mask_cvtepi32_ps((VecF)a, kAllLanes, (__m512i)a); }
RAYFUSION_AVX512_INLINE Mask NotEqual(VecF a, VecF b) { return _mm512_cmp_ps_mask(a, b, _CMP_NEQ_UQ); }  // NaN: set
RAYFUSION_AVX512_INLINE Mask Within(VecF a, VecF low, VecF high) {  // low <= a <= high (NaN: clear)
  return _mm512_cmp_ps_mask(a, low, _CMP_GE_OQ) & _mm512_cmp_ps_mask(a, high, _CMP_LE_OQ);
}
RAYFUSION_AVX512_INLINE VecF MaskAdd(VecF a, Mask m, VecF b) {  // a + b in the lanes of m, else a
  return _mm512_mask_add_ps(a, m, a, b);
}
#undef RAYFUSION_AVX512_INLINE
#endif

}  // namespace vec
}  // namespace kernels
}  // namespace rayfusion
