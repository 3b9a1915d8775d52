// The scalar math the CPU kernels share (kernels/*.cc), written so that GCC vectorises a loop of it
// (std::exp and std::tanh do not vectorise, c10::BFloat16's conversion branches on NaN): exp of a
// non-positive argument, tanh, ELU, bf16 <-> float on the raw bits, and max / min that keep a NaN.
// vec.h builds its 16-lane versions on the same constants, so a lane computes what the scalar does.
#pragma once

#include <cstdint>

// The templates below are also instantiated on vec.h's vectors (see there for -Wpsabi).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"

namespace rayfusion {
namespace kernels {
namespace math {

// exp(x) for x <= 0 to a few ulp: Cody-Waite reduction x = n ln2 + r, |r| <= ln2 / 2, a degree-6
// polynomial for e^r, and 2^n through the exponent bits. Arguments below -87 give ~1e-38 instead of
// denormals or 0 (only masked keys get there). ExpReduced is the reduction and the polynomial, shared by
// the float and the vector ExpNonPositive: returns e^r and sets n.
template <typename T>
inline __attribute__((always_inline)) T ExpReduced(T x, T& n) {
  // Round to nearest by adding and removing 1.5 * 2^23 (vectorises; floorf does not without -ffast-math).
  constexpr float kRound = 12582912.0f;
  n = (x * 1.44269504088896341f + kRound) - kRound;
  const T r = (x - n * 0.693359375f) + n * 2.12194440e-4f;
  T p = T{} + 1.9875691500e-4f;
  p = p * r + 1.3981999507e-3f;
  p = p * r + 8.3334519073e-3f;
  p = p * r + 4.1665795894e-2f;
  p = p * r + 1.6666665459e-1f;
  p = p * r + 5.0000001201e-1f;
  return p * r * r + r + 1.0f;
}

inline __attribute__((always_inline)) float ExpNonPositive(float x) {
  float n;
  const float p = ExpReduced(x < -87.0f ? -87.0f : x, n);
  const int32_t bits = (static_cast<int32_t>(n) + 127) << 23;
  float scale;
  __builtin_memcpy(&scale, &bits, sizeof(scale));
  return p * scale;
}

// tanh(x) to a few ulp: (1 - e) / (1 + e) with e = exp(-2 |x|), the sign restored; below |x| = 1/16, where
// 1 - e would cancel, the odd Taylor polynomial to x^7 (next term < 1e-12 relative). NaN stays NaN.
inline __attribute__((always_inline)) float Tanh(float x) {
  const float a = x < 0.0f ? -x : x;
  const float e = ExpNonPositive(-2.0f * a);
  const float large = (1.0f - e) / (1.0f + e);
  const float a2 = a * a;
  const float small = a * (1.0f + a2 * (-1.0f / 3.0f + a2 * (2.0f / 15.0f + a2 * (-17.0f / 315.0f))));
  const float t = a < 0.0625f ? small : large;
  return x < 0.0f ? -t : (x == x ? t : x);
}

// ELU (alpha 1) of z.
inline __attribute__((always_inline)) float Elu(float z) {
  const float e = ExpNonPositive(z < 0.0f ? z : 0.0f) - 1.0f;
  return z > 0.0f ? z : e;
}

// max / min that keep a NaN from either side (as max_pool2d and softmax's max do).
inline __attribute__((always_inline)) float MaxOrNan(float a, float b) { return (b > a || b != b) ? b : a; }
inline __attribute__((always_inline)) float MinOrNan(float a, float b) { return (b < a || b != b) ? b : a; }

// bf16 <-> float on the raw bits. To bf16: round to nearest even, NaN to the canonical quiet NaN (as c10's).
inline __attribute__((always_inline)) float FloatOfBf16(uint16_t bits) {
  const uint32_t wide = static_cast<uint32_t>(bits) << 16;
  float f;
  __builtin_memcpy(&f, &wide, sizeof(f));
  return f;
}

// A float's bits (U: uint32_t, or a GCC vector of them) rounded to nearest even at bf16's 16 bits (NaN
// not handled: the callers select the canonical NaN).
template <typename U>
inline __attribute__((always_inline)) U RoundedBf16Bits(U bits) {
  return (bits + 0x7FFFu + ((bits >> 16) & 1u)) >> 16;
}

inline __attribute__((always_inline)) uint16_t Bf16Of(float f) {
  uint32_t bits;
  __builtin_memcpy(&bits, &f, sizeof(bits));
  return static_cast<uint16_t>(f != f ? 0x7FC0u : RoundedBf16Bits(bits));
}

// A float or a bf16 value (raw bits) as a float, and a float stored as either: for kernels written once
// for both element types.
inline __attribute__((always_inline)) float AsFloat(float v) { return v; }
inline __attribute__((always_inline)) float AsFloat(uint16_t bf16_bits) { return FloatOfBf16(bf16_bits); }
inline __attribute__((always_inline)) void StoreAs(float v, float* out) { *out = v; }
inline __attribute__((always_inline)) void StoreAs(float v, uint16_t* bf16_bits) { *bf16_bits = Bf16Of(v); }

}  // namespace math
}  // namespace kernels
}  // namespace rayfusion

#pragma GCC diagnostic pop
