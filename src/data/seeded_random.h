// Seeded randomness for the data layer without global state: a counter-based splitmix64 generator,
// cheap to create per frame or per clip, and portable seed mixing, so a frame's samples, a clip's
// augmentation and a synthetic scene depend only on (seed, ids), in any thread and on any platform.
#pragma once

#include <cstdint>
#include <string>

namespace rayfusion {

class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : state_(seed) {}
  uint64_t Next() {
    uint64_t z = (state_ += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  }
  // Uniform in [0, 1), 53 random bits.
  double Uniform() { return static_cast<double>(Next() >> 11) * (1.0 / 9007199254740992.0); }
  // Uniform in [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // Uniform integer in [0, n), n > 0, without modulo bias.
  uint64_t Below(uint64_t n) {
    const uint64_t limit = UINT64_MAX - UINT64_MAX % n;
    uint64_t x;
    do {
      x = Next();
    } while (x >= limit);
    return x % n;
  }

 private:
  uint64_t state_;
};

// Combines two values into a well-mixed seed (order matters).
inline uint64_t MixSeed(uint64_t a, uint64_t b) {
  SplitMix64 rng(a ^ (b + 0x9E3779B97F4A7C15ULL + (a << 6) + (a >> 2)));
  return rng.Next();
}

// FNV-1a: the same on every platform (std::hash is not).
inline uint64_t HashString(const std::string& text) {
  uint64_t h = 1469598103934665603ULL;
  for (unsigned char c : text) {
    h ^= c;
    h *= 1099511628211ULL;
  }
  return h;
}

// The generator of one draw for one clip or frame: `purpose` keeps the streams of different draws apart
// (crop, thinning, density, ...), the sequence id and frame index make it the same in any thread and order.
inline SplitMix64 FrameRng(uint64_t seed, uint64_t purpose, const std::string& sequence_id, int64_t frame) {
  return SplitMix64(MixSeed(MixSeed(MixSeed(seed, purpose), HashString(sequence_id)), static_cast<uint64_t>(frame)));
}

}  // namespace rayfusion
