#include <gtest/gtest.h>

#include <cstdio>
#include <string>

#include "cli/command.h"
#include "cli/cli_testing.h"
#include "core/testing.h"

namespace rayfusion {
namespace {

using testing::RunRayfusion;

const std::string kScannet = (testing::SourceDir() / "configs" / "scannet.yaml").string();

TEST(Cli, InfoJsonShowsOverride) {
  const auto r = RunRayfusion({"info", "--config", kScannet, "model.num_planes=32", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("\"num_planes\": 32"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("\"libtorch_version\""), std::string::npos);
  EXPECT_NE(r.out.find("\"blas\""), std::string::npos);
  EXPECT_NE(r.out.find("\"datasets\""), std::string::npos);
  EXPECT_NE(r.out.find("\"total\""), std::string::npos);
}

TEST(Cli, TypoKeyFailsNamingIt) {
  const auto r = RunRayfusion({"info", "--config", kScannet, "model.num_plane=32"});
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("model.num_plane"), std::string::npos) << r.err;
}

TEST(Cli, ThreadsOptionSetsTorchThreads) {
  const auto r = RunRayfusion({"info", "system.threads=1", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("\"threads\": 1"), std::string::npos) << r.out;
}

TEST(Cli, AllKeysListsDocs) {
  const auto r = RunRayfusion({"info", "--all-keys"});
  ASSERT_EQ(r.code, 0);
  EXPECT_NE(r.out.find("model.num_planes (an integer)"), std::string::npos);
}

TEST(Cli, UsageErrorsAreNonZero) {
  EXPECT_NE(RunRayfusion({}).code, 0);
  EXPECT_NE(RunRayfusion({"frobnicate"}).code, 0);
}

}  // namespace
}  // namespace rayfusion
