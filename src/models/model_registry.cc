#include "models/model_registry.h"

#include <map>

#include "core/config.h"
#include "core/option_binder.h"
#include "models/compute_precision.h"
#include "models/kernels/kernel_path.h"
#include "models/rayfusion_model.h"

namespace rayfusion {

namespace {
Registry<DepthVideoModel>::Factory Variant(const std::string& name, FusionKind fusion, bool use_spn) {
  return [name, fusion, use_spn](const Config& cfg) -> DepthVideoModel {
    return std::make_shared<RayFusionModelImpl>(RayFusionModelOptions::FromConfig(cfg, name, fusion, use_spn));
  };
}
}  // namespace

const Registry<DepthVideoModel>& ModelRegistry() {
  static const Registry<DepthVideoModel>* registry = [] {
    auto* r = new Registry<DepthVideoModel>("model");
    r->Add("rayfusion", "C -> ray fusion -> R -> NLSPN (the paper's full model, 1.15 M)",
           Variant("rayfusion", FusionKind::kRay, true));
    r->Add("rayfusion_no_spn", "C -> ray fusion -> R (1.11 M)", Variant("rayfusion_no_spn", FusionKind::kRay, false));
    r->Add("rayfusion_single_view",
           "the full model's parameters, self-attention only on every frame (the paper's 'S' rows)",
           Variant("rayfusion_single_view", FusionKind::kRaySingleView, true));
    r->Add("rayfusion_no_fusion", "C -> R, the ablation's base 'A' (1.03 M)",
           Variant("rayfusion_no_fusion", FusionKind::kNone, false));
    r->Add("rayfusion_convgru", "C -> 3D ConvGRU fusion (NeuralRecon style) -> R (1.09 M)",
           Variant("rayfusion_convgru", FusionKind::kConvGru, false));
    return r;
  }();
  return *registry;
}

void ModelBuildOptions::Bind(OptionBinder& b) {
  b.Str("model.name", &name,
        "model from the model registry: rayfusion | rayfusion_no_spn | rayfusion_single_view | rayfusion_no_fusion | rayfusion_convgru");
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
  static const std::map<std::string, int64_t> kPaper = {{"rayfusion", 1150000},
                                                        {"rayfusion_no_spn", 1110000},
                                                        {"rayfusion_single_view", 1150000},
                                                        {"rayfusion_no_fusion", 1030000},
                                                        {"rayfusion_convgru", 1090000}};
  auto it = kPaper.find(name);
  RAYFUSION_CHECK(it != kPaper.end(), "no paper parameter count for model '", name, "'");
  return it->second;
}

}  // namespace rayfusion
