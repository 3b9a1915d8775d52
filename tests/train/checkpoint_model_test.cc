#include "train/checkpoint_model.h"

#include <gtest/gtest.h>

#include <sstream>

#include "config/config_tree.h"
#include "core/error.h"
#include "models/model_registry.h"
#include "support/testing.h"
#include "train/checkpoint.h"

namespace rayfusion {
namespace {

// A checkpoint of the default model trained with model.depth_max_m = 8, holding trained and averaged weights
// (two differently seeded models).
struct CheckpointSetup {
  CheckpointSetup() {
    cfg = LoadConfig("", {"model.spn.iterations=2", "model.depth_max_m=8"});
    torch::manual_seed(1);
    trained = BuildModel(cfg);
    torch::manual_seed(2);
    averaged = BuildModel(cfg);
    SaveCheckpoint(path, *trained, trained->Name(), nullptr, {}, cfg.ToYaml(false), averaged.get());
  }
  testing::TempDir dir;
  std::string path = (dir / "last.pt").string();
  Config cfg = DefaultConfig();
  DepthVideoModel trained{nullptr}, averaged{nullptr};
};

bool SameWeights(const torch::nn::Module& a, const torch::nn::Module& b) {
  const auto pa = a.named_parameters(), pb = b.named_parameters();
  for (const auto& p : pa)
    if (!torch::equal(p.value(), pb[p.key()])) return false;
  return pa.size() == pb.size();
}

TEST(CheckpointModel, TheConfigIsTheCheckpointsOwnUnlessAFileIsGivenWhoseModelKeysGiveWayToTheCheckpoints) {
  CheckpointSetup s;
  const Config embedded = ResolveConfigWithCheckpoint("", {"model.num_planes=12"}, s.path);
  EXPECT_DOUBLE_EQ(embedded.GetDouble("model.depth_max_m"), 8.0) << "the checkpoint's own config";
  EXPECT_EQ(embedded.GetInt("model.num_planes"), 12) << "then the overrides";
  EXPECT_EQ(embedded.GetInt("model.spn.iterations"), 2);

  testing::WriteFile(s.dir / "run.yaml", "model:\n  depth_max_m: 5.0\n  num_planes: 24\n  fusion:\n    gated: true\neval:\n  depth_max_m: 5.0\n");
  const Config file = ResolveConfigWithCheckpoint((s.dir / "run.yaml").string(), {"model.num_planes=12"}, s.path);
  EXPECT_DOUBLE_EQ(file.GetDouble("eval.depth_max_m"), 5.0) << "a config file replaces the embedded config";
  EXPECT_DOUBLE_EQ(file.GetDouble("model.depth_max_m"), 8.0) << "but the network stays the trained one";
  EXPECT_EQ(file.GetInt("model.spn.iterations"), 2) << "even where the file is silent";
  EXPECT_EQ(file.GetInt("model.num_planes"), 12) << "the command line still changes a model key";
  testing::WriteFile(s.dir / "carry.yaml", "model:\n  sample_accumulation:\n    max_age_frames: 7\n");
  EXPECT_EQ(ResolveConfigWithCheckpoint((s.dir / "carry.yaml").string(), {}, s.path)
                .GetInt("model.sample_accumulation.max_age_frames"),
            7)
      << "the file says how samples are carried: the network's input, not the network";
  EXPECT_NO_THROW(LoadModelFromCheckpoint(ResolveConfigWithCheckpoint((s.dir / "run.yaml").string(), {}, s.path), s.path))
      << "a config file of another network (other modules) still loads the checkpoint";
  EXPECT_DOUBLE_EQ(ResolveConfigWithCheckpoint("", {}, "").GetDouble("model.depth_max_m"),
                   DefaultConfig().GetDouble("model.depth_max_m"))
      << "no checkpoint: the defaults";

  const std::string bad = testing::ErrorMessageOf(
      [] { ResolveConfigWithEmbedded("", {}, "model: [unclosed", "model.pt"); });
  EXPECT_NE(bad.find("model.pt (embedded config)"), std::string::npos) << bad;
  const std::string missing = testing::ErrorMessageOf([&] { ResolveConfigWithCheckpoint("", {}, (s.dir / "none.pt").string()); });
  EXPECT_NE(missing.find("none.pt"), std::string::npos) << missing;
}

TEST(CheckpointModel, ACheckpointWrittenBeforeTheGatedFusionLoadsAsTheNetworkItWas) {
  testing::TempDir dir;
  const Config cfg = LoadConfig("", {"model.spn.iterations=2", "model.fusion.gated=false",
                                       "model.fusion.previous_residual=false"});
  const DepthVideoModel model = BuildModel(cfg);
  // Its embedded config as written then: without the two keys.
  std::string yaml;
  std::istringstream lines(cfg.ToYaml(false));
  for (std::string line; std::getline(lines, line);) {
    if (line.find("gated:") == std::string::npos && line.find("previous_residual:") == std::string::npos) yaml += line + "\n";
  }
  ASSERT_EQ(yaml.find("gated"), std::string::npos);
  const std::string path = (dir / "old.pt").string();
  SaveCheckpoint(path, *model, model->Name(), nullptr, {}, yaml);
  ASSERT_TRUE(DefaultConfig().GetBool("model.fusion.gated")) << "today's default differs from the old network";

  const Config own = ResolveConfigWithCheckpoint("", {}, path);
  EXPECT_FALSE(own.GetBool("model.fusion.gated"));
  EXPECT_FALSE(own.GetBool("model.fusion.previous_residual"));
  EXPECT_NO_THROW(LoadModelFromCheckpoint(own, path));
  testing::WriteFile(dir / "eval.yaml", "eval:\n  depth_max_m: 5.0\n");
  EXPECT_NO_THROW(LoadModelFromCheckpoint(ResolveConfigWithCheckpoint((dir / "eval.yaml").string(), {}, path), path));
  EXPECT_TRUE(ResolveConfigWithCheckpoint("", {"model.fusion.gated=true"}, path).GetBool("model.fusion.gated"))
      << "the command line still wins";
}

TEST(CheckpointModel, LoadsTheAveragedOrTheTrainedWeightsAsEvalWeightsSays) {
  CheckpointSetup s;
  Config cfg = ResolveConfigWithCheckpoint("", {}, s.path);
  cfg.Set("eval.weights", std::string("averaged"));
  const DepthVideoModel averaged = LoadModelFromCheckpoint(cfg, s.path);
  EXPECT_EQ(averaged->Name(), s.trained->Name());
  EXPECT_TRUE(SameWeights(*averaged, *s.averaged));
  cfg.Set("eval.weights", std::string("trained"));
  const DepthVideoModel trained = LoadModelFromCheckpoint(cfg, s.path);
  EXPECT_TRUE(SameWeights(*trained, *s.trained));
  EXPECT_FALSE(SameWeights(*trained, *s.averaged));

  const std::string missing = testing::ErrorMessageOf([&] { LoadModelFromCheckpoint(cfg, (s.dir / "none.pt").string()); });
  EXPECT_NE(missing.find("none.pt"), std::string::npos) << missing;
}

}  // namespace
}  // namespace rayfusion
