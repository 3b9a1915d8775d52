#include "core/file_util.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/error.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

TEST(FileUtil, ReadNumbersChecksCountAndTokensNamingTheFile) {
  testing::TempDir dir;
  testing::WriteFile(dir / "k.txt", "1 0 2\n0 3 4\n0 0 1\n");
  EXPECT_EQ(ReadNumbers(dir / "k.txt", 9).size(), 9u);
  try {
    ReadNumbers(dir / "k.txt", 16);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("k.txt"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("expected 16"), std::string::npos);
  }
  testing::WriteFile(dir / "bad.txt", "1 two 3");
  EXPECT_THROW(ReadNumbers(dir / "bad.txt"), Error);
  testing::WriteFile(dir / "inf.txt", "-inf nan 1");
  const auto v = ReadNumbers(dir / "inf.txt", 3);
  EXPECT_TRUE(std::isinf(v[0]));
  EXPECT_TRUE(std::isnan(v[1]));
  EXPECT_THROW(ReadTextFile(dir / "missing.txt"), Error);
}

TEST(FileUtil, ReadLinesSkipsBlankAndComments) {
  testing::TempDir dir;
  testing::WriteFile(dir / "l.txt", "a\n\n  # c\n b \r\n");
  EXPECT_EQ(ReadLines(dir / "l.txt"), (std::vector<std::string>{"a", "b"}));
}

}  // namespace
}  // namespace rayfusion
