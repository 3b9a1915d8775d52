#include "models/model_registry.h"

#include <memory>

#include "core/config.h"
#include "core/option_binder.h"
#include "models/compute_precision.h"
#include "models/kernels/kernel_path.h"
#include "models/rayfusion_model.h"

namespace rayfusion {

namespace {

// A variant with how the registry builds it.
struct VariantRecipe {
  ModelVariant variant;
  FusionKind fusion;
  bool use_spn;
};

const std::vector<VariantRecipe>& VariantRecipes() {
  static const std::vector<VariantRecipe> recipes = {
      {{"rayfusion", "C -> ray fusion -> R -> NLSPN (the paper's full model, 1.15 M)", "", "C + F + R + H", 1147353,
        1150000},
       FusionKind::kRay, true},
      {{"rayfusion_no_spn", "C -> ray fusion -> R (1.11 M)", "", "C + F + R", 1108848, 1110000}, FusionKind::kRay, false},
      {{"rayfusion_single_view",
        "the full model's parameters, self-attention only on every frame (the paper's 'S' rows)",
        "the paper's \"S\" rows", "the full model, self-attention only", 1147353, 1150000},
       FusionKind::kRaySingleView, true},
      {{"rayfusion_no_fusion", "C -> R, the ablation's base 'A' (1.03 M)", "the paper's base \"A\"", "C + R", 1036880,
        1030000},
       FusionKind::kNone, false},
      {{"rayfusion_convgru", "C -> 3D ConvGRU fusion (NeuralRecon style) -> R (1.09 M)",
        "ConvGRU fusion, NeuralRecon style", "C + GRU + R", 1092272, 1090000},
       FusionKind::kConvGru, false},
  };
  return recipes;
}

Registry<DepthVideoModel>::Factory Variant(const std::string& name, FusionKind fusion, bool use_spn) {
  return [name, fusion, use_spn](const Config& cfg) -> DepthVideoModel {
    return std::make_shared<RayFusionModelImpl>(RayFusionModelOptions::FromConfig(cfg, name, fusion, use_spn));
  };
}

// "rayfusion | rayfusion_no_spn | ...": the variants as model.name's doc lists them.
std::string VariantNameList() {
  std::string list;
  for (const ModelVariant& v : ModelVariants()) list += (list.empty() ? "" : " | ") + v.name;
  return list;
}

}  // namespace

const std::vector<ModelVariant>& ModelVariants() {
  static const std::vector<ModelVariant> variants = [] {
    std::vector<ModelVariant> out;
    for (const VariantRecipe& r : VariantRecipes()) out.push_back(r.variant);
    return out;
  }();
  return variants;
}

const Registry<DepthVideoModel>& ModelRegistry() {
  static const Registry<DepthVideoModel>* registry = [] {
    auto* r = new Registry<DepthVideoModel>("model");
    for (const VariantRecipe& v : VariantRecipes())
      r->Add(v.variant.name, v.variant.description, Variant(v.variant.name, v.fusion, v.use_spn));
    return r;
  }();
  return *registry;
}

void ModelBuildOptions::Bind(OptionBinder& b) {
  b.Str("model.name", &name, "model from the model registry: " + VariantNameList());
  b.Bool("system.cpu_training_kernels", &cpu_training_kernels,
         "train through the hand-written CPU kernels with hand-written gradients (src/models/kernels/kernel_path.h) "
         "where they apply; false = LibTorch's ops, as eager PyTorch runs them");
  b.Choice("system.precision", &precision,
           "arithmetic of the convolutions and linears (src/models/compute_precision.h): bf16 runs them through "
           "oneDNN's bf16 kernels (needs AVX-512; fast with AVX-512 BF16 or AMX, see rayfusion info). Training "
           "keeps fp32 inputs, outputs, weights, normalisation, softmax, losses and optimiser; inference keeps "
           "the volumes in bf16 from conv to conv (cost volume, fusion, the carried state) with the plane "
           "softmax, depths, confidence and NLSPN in fp32. auto = bf16 where the CPU has native bf16, else fp32",
           {"fp32", "bf16", "auto"});
}

void DeclareModelOptions(OptionBinder& b) {
  DeclareOptions<ModelBuildOptions>(b);
  DeclareOptions<DepthPlaneOptions>(b);  // before the model's options, which read the planes' keys
  DeclareOptions<RayFusionModelOptions>(b);
}

DepthVideoModel BuildModel(const Config& cfg) {
  const ModelBuildOptions o = ReadOptions<ModelBuildOptions>(cfg);
  kernels::SetCpuTrainingKernelsEnabled(o.cpu_training_kernels);
  SetComputePrecision(ParseComputePrecision(o.precision));
  return ModelRegistry().Build(o.name, cfg);
}

int64_t PaperParameterCount(const std::string& name) {
  for (const ModelVariant& v : ModelVariants())
    if (v.name == name) return v.paper_parameters;
  Fail("no paper parameter count for model '", name, "'");
}

}  // namespace rayfusion
