#include <gtest/gtest.h>

#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

#include "cli/command.h"
#include "core/file_util.h"
#include "models/fused_conv.h"
#include "support/cli_testing.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

using testing::ContainsAll;
using testing::RunRayfusion;

const std::string kScannet = (testing::SourceDir() / "configs" / "scannet.yaml").string();

TEST(Cli, InfoJsonShowsOverride) {
  const auto r = RunRayfusion({"info", "--config", kScannet, "model.num_planes=32", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(
      ContainsAll(r.out, {"\"num_planes\": 32", "\"libtorch_version\"", "\"blas\"", "\"datasets\"", "\"total\""}));
}

// The fused inference convolutions are optional (libdnnl-dev, scripts/setup.sh): a build configured without
// oneDNN says so in its info and has no library to name.
TEST(Cli, InfoJsonNamesTheOneDnnLibraryOfTheFusedConvolutions) {
  const auto r = RunRayfusion({"info", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  if (!FusedConvAvailable()) {
    EXPECT_NE(r.out.find("\"fused_inference_convs\": \"no "), std::string::npos) << r.out;
    GTEST_SKIP() << "built without oneDNN (RAYFUSION_HAVE_ONEDNN off): install libdnnl-dev and reconfigure";
  }
  EXPECT_NE(r.out.find("\"fused_inference_convs\": \"yes (oneDNN "), std::string::npos) << r.out;
}

// docs/architecture.md's variant table is the registry's, pasted between markers: it cannot drift.
TEST(Cli, TheArchitectureDocsVariantTableIsWhatTheRegistryPrints) {
  const auto r = RunRayfusion({"info", "--variants-markdown"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("| `rayfusion` | C + F + R + H | 1,147,353 | 1.15 M |"), std::string::npos) << r.out;
  const std::string doc = ReadTextFile(testing::SourceDir() / "docs" / "architecture.md");
  const std::string begin = "<!-- variants: rayfusion info --variants-markdown -->\n", end = "<!-- /variants -->";
  const size_t from = doc.find(begin), to = doc.find(end);
  ASSERT_NE(from, std::string::npos) << "no " << begin;
  ASSERT_NE(to, std::string::npos) << "no " << end;
  EXPECT_EQ(doc.substr(from + begin.size(), to - from - begin.size()), r.out)
      << "paste `build/rayfusion info --variants-markdown` between the markers of docs/architecture.md";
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
  // Ranges as a user writes them: integers as integers, reals in their shortest form.
  EXPECT_TRUE(ContainsAll(r.out, {"model.num_planes (an integer)", "system.threads (an integer) in [0, 1024]",
                                  "train.max_time_s (a number) in [0, 1e+12]"}));
  EXPECT_EQ(r.out.find(".000000"), std::string::npos);
}

TEST(Cli, UsageErrorsExitWithTwo) {
  EXPECT_EQ(RunRayfusion({}).code, 2);
  EXPECT_EQ(RunRayfusion({"frobnicate"}).code, 2);
  const auto missing = RunRayfusion({"eval", "--baseline", "nearest"});  // --output is required
  EXPECT_EQ(missing.code, 2);
  EXPECT_NE(missing.err.find("--output"), std::string::npos) << missing.err;
  EXPECT_EQ(RunRayfusion({"bench", "--frames", "0"}).code, 2);
  EXPECT_EQ(RunRayfusion({"eval", "--help"}).code, 0);
}

TEST(Cli, BenchMeasuresAFrameAndRefusesBadFlags) {
  const auto r = RunRayfusion({"bench", "--height", "32", "--width", "48", "--frames", "1", "--threads", "1", "--json"});
  ASSERT_EQ(r.code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out.substr(r.out.find('{')));
  EXPECT_EQ(j["variant"], "rayfusion");
  EXPECT_EQ(j["height_px"], 32);
  EXPECT_EQ(j["parameters"], 1147353);  // the paper's 1.15 M
  EXPECT_GT(j["median_ms"].get<double>(), 0.0);
  EXPECT_GT(j["peak_rss_mib"].get<double>(), 0.0);
  EXPECT_TRUE(j["stage_ms"].contains("fusion"));

  const auto allocator = RunRayfusion({"bench", "--allocator", "fancy"});
  EXPECT_EQ(allocator.code, 1);
  EXPECT_NE(allocator.err.find("fancy"), std::string::npos) << allocator.err;
  const auto half_size = RunRayfusion({"bench", "--height", "32"});
  EXPECT_EQ(half_size.code, 1);
  EXPECT_NE(half_size.err.find("--width"), std::string::npos) << half_size.err;
  const auto two = RunRayfusion({"bench", "--sgemm", "--profile"});
  EXPECT_EQ(two.code, 1);
  EXPECT_NE(two.err.find("choose one"), std::string::npos) << two.err;
}

}  // namespace
}  // namespace rayfusion
