// CRC-32 (IEEE 802.3, the polynomial of zip and png), the one implementation: the checkpoint reader checks
// its zip records with it, and the tests' png writers and fuzz harness compute chunk checksums with it.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace rayfusion {

// Continues `crc` (0 to start) over `size` bytes: Crc32Update(Crc32Update(0, a), b) == CRC of a then b.
uint32_t Crc32Update(uint32_t crc, const char* data, size_t size);
inline uint32_t Crc32(const std::string& bytes) { return Crc32Update(0, bytes.data(), bytes.size()); }

}  // namespace rayfusion
