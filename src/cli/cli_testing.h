// Runs the `rayfusion` CLI in-process for tests, capturing what it prints.
#pragma once

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "cli/command.h"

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

}  // namespace rayfusion::testing
