#include "core/config.h"
#include "core/renamed_config_keys.h"

#include <gtest/gtest.h>

#include "config/config_tree.h"
#include "core/file_util.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::TempDir;
using testing::WriteFile;

TEST(Config, DefaultsHaveDocsAndValidValues) {
  const Config cfg = DefaultConfig();
  EXPECT_EQ(cfg.GetInt("model.num_planes"), 16);
  EXPECT_DOUBLE_EQ(cfg.GetDouble("train.lr"), 1e-3);
  for (const auto& [key, e] : cfg.Entries()) EXPECT_FALSE(e.doc.empty()) << key << " has no doc";
}

TEST(Config, FileOverridesDefaultsAndCommandLineOverridesFile) {
  TempDir dir;
  WriteFile(dir / "a.yaml", "model:\n  num_planes: 32\n  depth_max_m: 6\ntrain:\n  lr_milestones: [1, 2]\n");
  Config cfg = LoadConfig((dir / "a.yaml").string(), {"model.num_planes=8", "data.name=void"});
  EXPECT_EQ(cfg.GetInt("model.num_planes"), 8);
  EXPECT_DOUBLE_EQ(cfg.GetDouble("model.depth_max_m"), 6.0);  // an int literal is accepted for a number
  EXPECT_EQ(cfg.GetIntList("train.lr_milestones"), (std::vector<int64_t>{1, 2}));
  EXPECT_EQ(cfg.GetString("data.name"), "void");
  EXPECT_EQ(cfg.Entry("model.num_planes").source, "command line");
  EXPECT_EQ(cfg.Entry("model.depth_max_m").source, (dir / "a.yaml").string());
}

TEST(Config, BaseInheritanceChainsRelativeToTheFile) {
  TempDir dir;
  WriteFile(dir / "base.yaml", "model:\n  num_planes: 24\n  depth_max_m: 5.0\n");
  WriteFile(dir / "sub" / "mid.yaml", "_base_: ../base.yaml\nmodel:\n  depth_max_m: 7.0\n");
  WriteFile(dir / "sub" / "top.yaml", "_base_: mid.yaml\ntrain:\n  lr: 0.01\n");
  const Config cfg = LoadConfig((dir / "sub" / "top.yaml").string());
  EXPECT_EQ(cfg.GetInt("model.num_planes"), 24);
  EXPECT_DOUBLE_EQ(cfg.GetDouble("model.depth_max_m"), 7.0);
  EXPECT_DOUBLE_EQ(cfg.GetDouble("train.lr"), 0.01);
  EXPECT_EQ(cfg.Files().size(), 3u);
}

TEST(Config, BaseCycleIsAnError) {
  TempDir dir;
  WriteFile(dir / "a.yaml", "_base_: b.yaml\n");
  WriteFile(dir / "b.yaml", "_base_: a.yaml\n");
  EXPECT_THROW(LoadConfig((dir / "a.yaml").string()), ConfigError);
}

TEST(Config, RenamedKeysStillLoadUnderTheirNewNames) {
  // What a checkpoint written before the rename embeds.
  Config cfg = DefaultConfig();
  cfg.MergeYamlText("eval:\n  tsdf:\n    enabled: true\n    voxel_size_m: 0.02\ntrain:\n  dist:\n    timeout_s: 9\n",
                    "old checkpoint");
  EXPECT_TRUE(cfg.GetBool("eval.reconstruction.enabled"));
  EXPECT_DOUBLE_EQ(cfg.GetDouble("eval.reconstruction.voxel_size_m"), 0.02);
  EXPECT_DOUBLE_EQ(cfg.GetDouble("train.distributed.timeout_s"), 9.0);
  cfg.MergeOverrides({"eval.tsdf.truncation_m=0.2"});
  EXPECT_DOUBLE_EQ(cfg.GetDouble("eval.reconstruction.truncation_m"), 0.2);
  // Every new name is declared, no old name is (else the rename would never apply).
  const Config defaults = DefaultConfig();
  for (const auto& [old_key, new_key] : RenamedConfigKeys()) {
    EXPECT_TRUE(defaults.Has(new_key)) << new_key;
    EXPECT_FALSE(defaults.Has(old_key)) << old_key;
  }
}

TEST(Config, UnknownKeyNamesKeyAndFile) {
  TempDir dir;
  WriteFile(dir / "typo.yaml", "model:\n  num_plane: 32\n");
  const std::string msg = testing::ErrorMessageOf([&] { LoadConfig((dir / "typo.yaml").string()); });
  EXPECT_NE(msg.find("model.num_plane"), std::string::npos) << msg;
  EXPECT_NE(msg.find("typo.yaml"), std::string::npos) << msg;
  EXPECT_NE(msg.find("model.num_planes"), std::string::npos) << "suggestion missing: " << msg;
  const std::string cli = testing::ErrorMessageOf([&] { LoadConfig("", {"modle.num_planes=3"}); });
  EXPECT_NE(cli.find("modle.num_planes"), std::string::npos) << cli;
  EXPECT_NE(cli.find("command line"), std::string::npos) << cli;
}

TEST(Config, WrongTypesAndRangesAreErrors) {
  EXPECT_NE(testing::ErrorMessageOf([] { LoadConfig("", {"model.num_planes=abc"}); }).find("integer"), std::string::npos);
  EXPECT_NE(testing::ErrorMessageOf([] { LoadConfig("", {"model.num_planes=2.5"}); }).find("integer"), std::string::npos);
  EXPECT_NE(testing::ErrorMessageOf([] { LoadConfig("", {"model.num_planes=1"}); }).find("out of range"), std::string::npos);
  EXPECT_NE(testing::ErrorMessageOf([] { LoadConfig("", {"train.lr_milestones=3"}); }).find("list"), std::string::npos);
  EXPECT_NE(testing::ErrorMessageOf([] { LoadConfig("", {"data.augment.hflip=maybe"}); }).find("true/false"), std::string::npos);
  EXPECT_NE(testing::ErrorMessageOf([] { LoadConfig("", {"system.device=tpu"}); }).find("not one of"), std::string::npos);
  EXPECT_NE(testing::ErrorMessageOf([] { LoadConfig("", {"train.lr=.nan"}); }).find("finite"), std::string::npos);
  EXPECT_NE(testing::ErrorMessageOf([] { LoadConfig("", {"novalue"}); }).find("key.sub=value"), std::string::npos);
  // A section given a scalar is a type error on the first leaf it would hide: the key is unknown.
  EXPECT_NE(testing::ErrorMessageOf([] { LoadConfig("", {"model=3"}); }).find("unknown config key 'model'"), std::string::npos);
}

TEST(Config, InvalidYamlNamesTheFile) {
  TempDir dir;
  WriteFile(dir / "bad.yaml", "model: [unclosed\n");
  EXPECT_NE(testing::ErrorMessageOf([&] { LoadConfig((dir / "bad.yaml").string()); }).find("bad.yaml"), std::string::npos);
  EXPECT_NE(testing::ErrorMessageOf([&] { LoadConfig((dir / "missing.yaml").string()); }).find("does not exist"), std::string::npos);
}

TEST(Config, BadBaseEntriesAndKeysAreConfigErrorsNamingTheFile) {
  TempDir dir;
  fs::create_directories(dir / "folder");
  WriteFile(dir / "base.yaml", "model:\n  num_planes: 8\n");
  for (const char* base : {"folder", "''", "~", "{file: base.yaml}", "[[base.yaml]]", "missing.yaml", "[base.yaml, gone.yaml]"}) {
    SCOPED_TRACE(base);
    WriteFile(dir / "run.yaml", std::string("_base_: ") + base + "\n");
    try {
      LoadConfig((dir / "run.yaml").string());
      ADD_FAILURE() << "accepted";
    } catch (const Error& e) {  // a ConfigError is a rayfusion::Error
      EXPECT_NE(std::string(e.what()).find((dir / "run.yaml").string()), std::string::npos) << e.what();
    }
  }
  WriteFile(dir / "run.yaml", "? [a, b]\n: 1\n");
  EXPECT_NE(testing::ErrorMessageOf([&] { LoadConfig((dir / "run.yaml").string()); }).find("run.yaml"), std::string::npos);
  EXPECT_NE(testing::ErrorMessageOf([&] { LoadConfig((dir / "folder").string()); }).find("is not a file"), std::string::npos);
  WriteFile(dir / "run.yaml", "_base_: base.yaml\n");
  EXPECT_EQ(LoadConfig((dir / "run.yaml").string()).GetInt("model.num_planes"), 8);
}

TEST(Config, SavedYamlReloadsToTheSameValues) {
  TempDir dir;
  Config cfg = LoadConfig("", {"model.num_planes=32", "train.lr_milestones=[3, 4]", "data.root=/tmp/x y",
                                 "train.lr=0.5", "data.kitti.cameras=[image_02]"});
  cfg.Save((dir / "resolved.yaml").string());
  const Config again = LoadConfig((dir / "resolved.yaml").string());
  EXPECT_EQ(again.ToJson(), cfg.ToJson());
  EXPECT_NE(ReadTextFile(dir / "resolved.yaml").find("# D, depth hypothesis planes"), std::string::npos);
}

TEST(Config, JsonIsNested) {
  const Config cfg = LoadConfig("", {"model.num_planes=32"});
  EXPECT_NE(cfg.ToJson(-1).find("\"num_planes\":32"), std::string::npos);
}

TEST(Config, ShippedConfigsLoad) {
  for (const char* name : {"scannet", "void", "kitti", "synthetic", "hololens", "hololens_half", "kitti_real"}) {
    const auto path = testing::SourceDir() / "configs" / (std::string(name) + ".yaml");
    SCOPED_TRACE(path.string());
    const Config cfg = LoadConfig(path.string());
    EXPECT_EQ(cfg.GetInt("model.num_planes"), 16);
  }
  const Config kitti = LoadConfig((testing::SourceDir() / "configs" / "kitti.yaml").string());
  EXPECT_DOUBLE_EQ(kitti.GetDouble("model.depth_max_m"), 90.0);
  EXPECT_EQ(kitti.GetInt("data.augment.crop_width"), 1216);
  EXPECT_EQ(kitti.GetDoubleList("eval.distance_bands_m"), (std::vector<double>{0, 20, 40, 80}));
  EXPECT_DOUBLE_EQ(kitti.GetDouble("eval.max_pose_jump_m"), 5.0) << "KITTI frames are 1-3 m apart";
  // The real-KITTI recipe: bottom crops of the resized frames, the paper's range, its own split in time.
  const Config real = LoadConfig((testing::SourceDir() / "configs" / "kitti_real.yaml").string());
  EXPECT_EQ(real.GetString("data.augment.crop_rows"), "bottom");
  EXPECT_EQ(real.GetInt("data.augment.crop_height"), 128);
  EXPECT_DOUBLE_EQ(real.GetDouble("model.depth_max_m"), 90.0);
  EXPECT_EQ(real.GetString("data.sparse.policy"), "dataset");
  EXPECT_EQ(real.GetIntList("data.test_frames"), (std::vector<int64_t>{31, 41}));
  EXPECT_DOUBLE_EQ(real.GetDouble("eval.max_pose_jump_m"), 5.0);
  const Config walk = LoadConfig((testing::SourceDir() / "configs" / "hololens.yaml").string());
  EXPECT_DOUBLE_EQ(walk.GetDouble("data.augment.sparse_density_min"), 0.05);
  EXPECT_TRUE(walk.GetBool("model.nearest_fill_gate"));
  EXPECT_EQ(walk.GetString("model.nearest_fill_gate_fill"), "neighbours");
  EXPECT_EQ(walk.GetInt("model.sample_accumulation.max_age_frames"), 10);
}

}  // namespace
}  // namespace rayfusion
