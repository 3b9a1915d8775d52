// Test helpers shared by every test target.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <functional>
#include <string>

#include "core/non_copyable.h"

namespace rayfusion::testing {

// A fresh, empty folder under the system temp dir, removed when the object dies.
class TempDir : NonCopyable {
 public:
  TempDir();
  ~TempDir();
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& name) const { return path_ / name; }

 private:
  std::filesystem::path path_;
};

// The project's source folder (RAYFUSION_SOURCE_DIR, set by ctest; falls back to the working dir).
std::filesystem::path SourceDir();

// ../shared/data relative to the source folder; empty when absent.
std::filesystem::path SharedDataDir();

// The message of the exception `fn` throws; empty when it throws nothing.
std::string ErrorMessageOf(const std::function<void()>& fn);

// Writes `text` to `path` (creating folders).
void WriteFile(const std::filesystem::path& path, const std::string& text);

}  // namespace rayfusion::testing

// Skips the current test with a clear message when ../shared/data is absent.
#define RAYFUSION_REQUIRE_SHARED_DATA()                                                          \
  do {                                                                                            \
    if (::rayfusion::testing::SharedDataDir().empty())                                            \
      GTEST_SKIP() << "../shared/data is absent: real-sample test skipped";                       \
  } while (0)
