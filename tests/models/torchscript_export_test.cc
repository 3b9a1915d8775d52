#include "models/torchscript_export.h"

#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "models/model_registry.h"
#include "models/rayfusion_model.h"
#include "support/fusion_gate_test_util.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;

constexpr int64_t kH = 32, kW = 48;

// Frame t of a short sequence: the camera moves 4 cm per frame along x, so states overlap and fuse.
StepInput MakeFrame(int64_t t) {
  torch::manual_seed(100 + t);
  StepInput in;
  in.rgb = torch::rand({1, 3, kH, kW});
  in.sparse_depth_m = torch::where(torch::rand({1, 1, kH, kW}) < 0.05, torch::rand({1, 1, kH, kW}) * 6 + 1.0,
                                   torch::zeros({1, 1, kH, kW}));
  in.K = torch::tensor({{0.9 * kW, 0.0, 0.5 * (kW - 1)}, {0.0, 0.9 * kW, 0.5 * (kH - 1)}, {0.0, 0.0, 1.0}}).unsqueeze(0);
  in.cam_to_world = torch::eye(4).unsqueeze(0).clone();
  in.cam_to_world.index_put_({0, 0, 3}, 0.04 * static_cast<double>(t));
  return in;
}

std::shared_ptr<RayFusionModelImpl> Build(const std::string& name, const std::vector<std::string>& overrides = {}) {
  Config cfg = DefaultConfig();
  cfg.Set("model.name", name);
  cfg.MergeOverrides({"model.depth_max_m=8", "model.spn.iterations=2"});
  cfg.MergeOverrides(overrides);
  torch::manual_seed(7);
  auto model = std::dynamic_pointer_cast<RayFusionModelImpl>(BuildModel(cfg));
  testing::OpenFusionGates(*model);  // a closed gate would make the carried state change nothing
  // Non-trivial BN statistics so eval mode (running stats, not batch stats) is what gets traced.
  torch::NoGradGuard no_grad;
  for (auto& b : model->named_buffers())
    if (b.key().find("running_var") != std::string::npos) b.value().uniform_(0.5, 1.5);
  model->eval();
  return model;
}

double MaxAbsDiff(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }

bool PythonHasTorch() { return std::system("/usr/bin/python3 -c 'import torch' >/dev/null 2>&1") == 0; }

// Exports `name`, runs three frames eagerly and through the loaded file with the state carried, and
// writes the inputs and eager outputs to `cases` (torch::pickle_save: torch.load reads it).
void ExportAndCompare(const std::string& name, const fs::path& dir, double* worst_fused_effect = nullptr,
                      const std::vector<std::string>& overrides = {}) {
  auto model = Build(name, overrides);
  const fs::path file = dir / (name + ".pt");
  ExportTorchScript(*model, {kH, kW, 1}, "model:\n  name: " + name + "\n", file);
  auto exported = LoadTorchScriptModel(file.string());
  EXPECT_EQ(exported->Name(), name);
  EXPECT_EQ(exported->metadata().height_px, kH);
  EXPECT_EQ(exported->metadata().width_px, kW);
  EXPECT_EQ(exported->metadata().num_planes, 16);
  EXPECT_EQ(exported->ParameterCounts().at("total"), model->ParameterCounts().at("total"));

  torch::NoGradGuard no_grad;
  c10::Dict<std::string, torch::Tensor> cases;
  FusionState eager_state, exported_state;
  double fused_effect = 0.0;
  for (int64_t t = 0; t < 3; ++t) {
    const StepInput in = MakeFrame(t);
    const StepOutput eager = model->Step(in, eager_state);  // the first frame: an undefined state
    const StepOutput traced = exported->Step(in, exported_state);
    EXPECT_LE(MaxAbsDiff(eager.depth_m, traced.depth_m), 1e-5) << name << " frame " << t;
    EXPECT_LE(MaxAbsDiff(eager.confidence, traced.confidence), 1e-5) << name << " frame " << t;
    EXPECT_LE(MaxAbsDiff(eager.state.volume, traced.state.volume), 1e-5) << name << " frame " << t;
    EXPECT_EQ(eager.state.samples.defined(), traced.state.samples.defined()) << name << " frame " << t;
    if (eager.state.samples.defined()) {
      EXPECT_LE(MaxAbsDiff(eager.state.samples, traced.state.samples), 1e-5) << name << " frame " << t;
    }
    if (t > 0) fused_effect = std::max(fused_effect, MaxAbsDiff(eager.depth_m, model->Step(in, FusionState()).depth_m));
    eager_state = eager.state;
    exported_state = traced.state;
    const std::string s = std::to_string(t);
    cases.insert("rgb_" + s, in.rgb);
    cases.insert("sparse_depth_m_" + s, in.sparse_depth_m);
    cases.insert("K_" + s, in.K);
    cases.insert("cam_to_world_" + s, in.cam_to_world);
    cases.insert("depth_m_" + s, eager.depth_m);
    cases.insert("confidence_" + s, eager.confidence);
  }
  cases.insert("num_frames", torch::tensor(3));
  const std::vector<char> bytes = torch::pickle_save(c10::IValue(cases));
  AtomicWriteFile(dir / (name + "_cases.pt"), std::string(bytes.begin(), bytes.end()));
  if (worst_fused_effect) *worst_fused_effect = fused_effect;
}

TEST(TorchScriptExport, ThreeFramesWithTheStateCarriedMatchTheEagerModel) {
  testing::TempDir dir;
  double fused_effect = 0.0;
  ExportAndCompare("rayfusion", dir.path(), &fused_effect);
  // The carried state must change the result, or the comparison above would not cover fusion.
  EXPECT_GT(fused_effect, 1e-4);
}

TEST(TorchScriptExport, TheNearestSamplePriorTracesAndFollowsEachFramesSamples) {
  // Each frame has other samples: a prior frozen at the trace's example frame would differ on frames 1-2.
  testing::TempDir dir;
  ExportAndCompare("rayfusion", dir.path(), nullptr, {"model.cost_volume.sparse_prior=nearest"});
}

TEST(TorchScriptExport, CarriedSamplesAndTheNeighbourFillGateTraceWithTheStateSamplesInput) {
  testing::TempDir dir;
  // The gate's neighbour fill (NeighbourSampleFill: jump flooding, gathers, integer division) traces too;
  // the nearest-sample prior test above covers the plain nearest fill.
  const std::vector<std::string> overrides = {"model.sample_accumulation.max_age_frames=5", "model.nearest_fill_gate=true",
                                              "model.nearest_fill_gate_fill=neighbours"};
  double fused_effect = 0.0;
  ExportAndCompare("rayfusion", dir.path(), &fused_effect, overrides);
  EXPECT_GT(fused_effect, 1e-4);
  const TorchScriptMetadata m = LoadTorchScriptModel((dir.path() / "rayfusion.pt").string())->metadata();
  EXPECT_EQ(m.state_samples_shape, (std::vector<int64_t>{1, 2, kH, kW}));
  EXPECT_NE(m.ToJson().find("\"state_samples\""), std::string::npos);
  // Without accumulation the file keeps the 7-input signature.
  ExportAndCompare("rayfusion_no_fusion", dir.path());
  EXPECT_TRUE(LoadTorchScriptModel((dir.path() / "rayfusion_no_fusion.pt").string())->metadata().state_samples_shape.empty());
}

TEST(TorchScriptExport, VariantsWithoutOrWithOtherFusionExportWithTheSameSignature) {
  testing::TempDir dir;
  for (const std::string name : {"rayfusion_no_fusion", "rayfusion_single_view", "rayfusion_convgru"}) ExportAndCompare(name, dir.path());
}

TEST(TorchScriptExport, PythonReproducesTheNumbers) {
  if (!PythonHasTorch()) GTEST_SKIP() << "/usr/bin/python3 cannot import torch (install python3-torch): skipped";
  testing::TempDir dir;
  ExportAndCompare("rayfusion", dir.path());
  const fs::path script = testing::SourceDir() / "scripts" / "check_torchscript.py";
  ASSERT_TRUE(fs::exists(script)) << script;
  const fs::path log = dir / "python.log";
  const std::string cmd = StrCat("/usr/bin/python3 '", script.string(), "' '", (dir / "rayfusion.pt").string(), "' '",
                                 (dir / "rayfusion_cases.pt").string(), "' --tolerance 1e-5 > '", log.string(), "' 2>&1");
  const int code = std::system(cmd.c_str());
  const std::string out = ReadTextFile(log);
  EXPECT_EQ(code, 0) << out;
  EXPECT_NE(out.find("max abs difference"), std::string::npos) << out;
}

TEST(TorchScriptExport, RefusesOtherSizesAndForeignFiles) {
  testing::TempDir dir;
  auto model = Build("rayfusion_no_spn");
  const fs::path file = dir / "m.pt";
  ExportTorchScript(*model, {kH, kW, 1}, "", file);
  auto exported = LoadTorchScriptModel(file.string());
  StepInput other = MakeFrame(0);
  other.rgb = torch::rand({1, 3, 40, 48});
  other.sparse_depth_m = torch::zeros({1, 1, 40, 48});
  const std::string size_error = testing::ErrorMessageOf([&] { exported->Step(other, FusionState()); });
  EXPECT_NE(size_error.find(file.string()), std::string::npos) << size_error;
  EXPECT_NE(size_error.find("32 x 48"), std::string::npos) << size_error;
  EXPECT_NE(size_error.find("40 x 48"), std::string::npos) << size_error;

  // Sizes the model cannot take.
  EXPECT_NE(testing::ErrorMessageOf([&] { TraceStep(*model, {0, kW, 1}, nullptr); }).find("height and width"),
            std::string::npos);
  // Missing, truncated and foreign files name the file.
  EXPECT_NE(testing::ErrorMessageOf([&] { LoadTorchScriptModel((dir / "none.pt").string()); }).find("none.pt"),
            std::string::npos);
  const std::string bytes = ReadTextFile(file);
  AtomicWriteFile(dir / "cut.pt", bytes.substr(0, bytes.size() / 2));
  EXPECT_NE(testing::ErrorMessageOf([&] { LoadTorchScriptModel((dir / "cut.pt").string()); }).find("cut.pt"),
            std::string::npos);
  torch::jit::Module plain("__torch__.Plain");
  plain.define("def forward(self, x):\n    return x\n");
  plain.save((dir / "plain.pt").string());
  const std::string foreign = testing::ErrorMessageOf([&] { LoadTorchScriptModel((dir / "plain.pt").string()); });
  EXPECT_NE(foreign.find("rayfusion export"), std::string::npos) << foreign;
}

}  // namespace
}  // namespace rayfusion
