#include "core/crc32.h"

#include <gtest/gtest.h>

namespace rayfusion {
namespace {

// The standard check values of CRC-32/IEEE, and the continuation property the checkpoint reader relies on
// (it checks records chunk by chunk).
TEST(Crc32, StandardCheckValuesAndChunkedUpdates) {
  EXPECT_EQ(Crc32(""), 0x00000000u);
  EXPECT_EQ(Crc32("123456789"), 0xCBF43926u);
  EXPECT_EQ(Crc32("The quick brown fox jumps over the lazy dog"), 0x414FA339u);
  const std::string text = "The quick brown fox jumps over the lazy dog";
  const uint32_t first = Crc32Update(0, text.data(), 10);
  EXPECT_EQ(Crc32Update(first, text.data() + 10, text.size() - 10), Crc32(text));
  EXPECT_EQ(Crc32Update(0, "", 0), 0u);
}

}  // namespace
}  // namespace rayfusion
