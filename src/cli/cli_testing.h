// Runs the `rayfusion` CLI in-process for tests, capturing what it prints.
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

#include "cli/command.h"
#include "core/testing.h"

namespace rayfusion::testing {

struct CliResult {
  int code;
  std::string out;
  std::string err;
};

inline CliResult RunRayfusion(std::vector<std::string> args) {
  args.insert(args.begin(), "rayfusion");
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  ::testing::internal::CaptureStdout();
  ::testing::internal::CaptureStderr();
  const int code = cli::RunCli(static_cast<int>(argv.size()), argv.data());
  CliResult r{code, ::testing::internal::GetCapturedStdout(), ::testing::internal::GetCapturedStderr()};
  return r;
}

// The real `rayfusion` binary (RAYFUSION_BINARY_DIR/rayfusion, set by ctest; else build/rayfusion under the
// source folder), for tests that need separate processes.
inline std::string RayfusionBinary() {
  const char* dir = std::getenv("RAYFUSION_BINARY_DIR");
  return ((dir != nullptr ? std::filesystem::path(dir) : SourceDir() / "build") / "rayfusion").string();
}

}  // namespace rayfusion::testing
