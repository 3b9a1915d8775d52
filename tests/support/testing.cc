#include "support/testing.h"

#include <atomic>
#include <cstdlib>
#include <fstream>
#include <random>
#include <unistd.h>

namespace rayfusion::testing {

namespace fs = std::filesystem;

TempDir::TempDir() {
  static std::atomic<int> counter{0};
  std::random_device rd;
  path_ = fs::temp_directory_path() /
          ("rayfusion_test_" + std::to_string(::getpid()) + "_" + std::to_string(counter++) + "_" + std::to_string(rd()));
  fs::create_directories(path_);
}

TempDir::~TempDir() {
  std::error_code ec;
  fs::remove_all(path_, ec);
}

fs::path SourceDir() {
  if (const char* dir = std::getenv("RAYFUSION_SOURCE_DIR")) return dir;
  return fs::current_path();
}

fs::path SharedDataDir() {
  const fs::path dir = SourceDir() / ".." / "shared" / "data";
  return fs::is_directory(dir) ? fs::weakly_canonical(dir) : fs::path();
}

std::string ErrorMessageOf(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

void WriteFile(const fs::path& path, const std::string& text) {
  if (path.has_parent_path()) fs::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary);
  out << text;
}

}  // namespace rayfusion::testing
