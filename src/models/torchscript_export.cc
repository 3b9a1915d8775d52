#include "models/torchscript_export.h"

#include <ATen/CPUGeneratorImpl.h>
#include <torch/csrc/jit/frontend/tracer.h>

#include <spdlog/spdlog.h>

#include <chrono>
#include <ctime>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/error.h"
#include "core/file_util.h"
#include "models/rayfusion_model.h"

namespace rayfusion {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr const char* kInputNames[] = {"rgb",          "sparse_depth_m",     "K",          "cam_to_world",
                                       "state_volume", "state_cam_to_world", "state_valid", "state_samples"};

// The forward's input names: the last (state_samples) only for a model that carries samples.
std::vector<std::string> InputNames(bool carries_samples) {
  return std::vector<std::string>(std::begin(kInputNames), std::end(kInputNames) - (carries_samples ? 0 : 1));
}

std::vector<std::string> OutputNames(bool carries_samples) {
  std::vector<std::string> names = {"depth_m", "confidence", "state_volume", "state_cam_to_world", "state_valid"};
  if (carries_samples) names.push_back("state_samples");
  return names;
}

std::string UtcNow() {
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&now, &tm);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

std::string TypeAtom(const std::string& path) {
  std::string atom = path;
  for (char& c : atom)
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  return atom;
}

// A torch::jit::Module tree mirroring `m`, holding the very same parameter and buffer tensors: the tracer
// recognises them by identity and records them as attributes of `self` instead of constants.
torch::jit::Module MirrorModule(const torch::nn::Module& m, const std::string& path,
                                const std::shared_ptr<torch::jit::CompilationUnit>& cu) {
  torch::jit::Module jm(c10::QualifiedName("__torch__.rayfusion." + TypeAtom(path)), cu, /*shouldMangle=*/true);
  for (const auto& p : m.named_parameters(/*recurse=*/false))
    if (p.value().defined()) jm.register_parameter(p.key(), p.value(), /*is_buffer=*/false);
  for (const auto& b : m.named_buffers(/*recurse=*/false))
    if (b.value().defined()) jm.register_buffer(b.key(), b.value());
  for (const auto& c : m.named_children()) jm.register_module(c.key(), MirrorModule(*c.value(), path + "_" + c.key(), cu));
  return jm;
}

// A plausible frame: values only matter for the export's self-check (the trace records shapes, not data).
// Frame `t` moves the camera 5 cm along x so that the carried state is actually fused.
StepInput ExampleFrame(int64_t B, int64_t H, int64_t W, int64_t t, double depth_min_m, double depth_max_m,
                       torch::Device device) {
  // Its own generator: exporting must not move the global RNG.
  torch::Generator gen = at::detail::createCPUGenerator(1234 + t);
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat32).device(device);
  auto rand = [&](std::vector<int64_t> sizes) { return torch::rand(sizes, gen, torch::kFloat32).to(device); };
  StepInput in;
  in.rgb = rand({B, 3, H, W});
  const double lo = depth_min_m + 0.1 * (depth_max_m - depth_min_m), hi = depth_min_m + 0.5 * (depth_max_m - depth_min_m);
  const torch::Tensor depth = lo + (hi - lo) * rand({B, 1, H, W});
  in.sparse_depth_m = depth * (rand({B, 1, H, W}) < 0.05).to(torch::kFloat32);
  const double f = static_cast<double>(std::max(H, W));
  in.K = torch::tensor({f, 0.0, 0.5 * W, 0.0, f, 0.5 * H, 0.0, 0.0, 1.0}, f32).view({1, 3, 3}).repeat({B, 1, 1});
  torch::Tensor pose = torch::eye(4, f32);
  pose.index_put_({0, 3}, 0.05 * static_cast<double>(t));
  in.cam_to_world = pose.unsqueeze(0).repeat({B, 1, 1});
  return in;
}

double MaxAbsDiff(const torch::Tensor& a, const torch::Tensor& b) {
  return (a.to(torch::kFloat64) - b.to(torch::kFloat64)).abs().max().item<double>();
}

c10::IValue TensorTuple(const std::vector<torch::Tensor>& tensors) {
  std::vector<c10::IValue> values(tensors.begin(), tensors.end());
  return c10::ivalue::Tuple::create(std::move(values));
}

torch::Tensor Element(const c10::IValue& tuple, size_t i) { return tuple.toTupleRef().elements().at(i).toTensor(); }

// The traced function: the forward's inputs as a stack -> the step's outputs as one tuple.
torch::jit::Stack RunStep(RayFusionModelImpl& model, const torch::jit::Stack& in, bool carries_samples) {
  StepInput si;
  si.rgb = in[0].toTensor();
  si.sparse_depth_m = in[1].toTensor();
  si.K = in[2].toTensor();
  si.cam_to_world = in[3].toTensor();
  FusionState state;
  state.volume = in[4].toTensor();
  state.cam_to_world = in[5].toTensor();
  state.valid = in[6].toTensor();
  if (carries_samples) state.samples = in[7].toTensor();
  const StepOutput out = model.Step(si, state);
  std::vector<torch::Tensor> results = {out.depth_m, out.confidence, out.state.volume, out.state.cam_to_world,
                                        out.state.valid};
  if (carries_samples) results.push_back(out.state.samples);
  return {TensorTuple(results)};
}

// initial_state(): the first frame's state, so users need not know its shapes (samples_shape empty: none).
void DefineInitialState(torch::jit::Module& module, const std::vector<int64_t>& state_shape,
                        const std::vector<int64_t>& samples_shape, int64_t B) {
  auto list = [](const std::vector<int64_t>& sizes) {
    std::string text;
    for (int64_t s : sizes) text += StrCat(text.empty() ? "" : ", ", s);
    return text;
  };
  module.define(StrCat("def initial_state(self):\n",
                       "    return (torch.zeros([", list(state_shape), "]), torch.eye(4).unsqueeze(0).repeat([", B,
                       ", 1, 1]), ",
                       "torch.zeros([", B, "]) > 0.0",  // a bool false per sample (no resolver for torch.bool here)
                       samples_shape.empty() ? std::string() : StrCat(", torch.zeros([", list(samples_shape), "])"),
                       ")\n"));
}

}  // namespace

std::string TorchScriptMetadata::ToJson() const {
  const int64_t B = batch_size, H = height_px, W = width_px;
  const bool carries = !state_samples_shape.empty();
  json j = {
      {"format", "rayfusion-torchscript-step"},
      {"format_version", 1},
      {"model_name", model_name},
      {"height_px", H},
      {"width_px", W},
      {"batch_size", B},
      {"num_planes", num_planes},
      {"depth_min_m", depth_min_m},
      {"depth_max_m", depth_max_m},
      {"units", "metres"},
      {"dtype", "float32"},
      {"device", "cpu"},
      {"state_volume_shape", state_volume_shape},
      {"exported_at", exported_at},
      {"forward",
       {{"inputs", InputNames(carries)},
        {"outputs", OutputNames(carries)},
        {"first_frame", "pass initial_state(): zero volume, identity pose, valid = false (= no previous frame)"}}},
      {"inputs",
       {{"rgb", StrCat(B, " x 3 x ", H, " x ", W, " float32, RGB in [0, 1]")},
        {"sparse_depth_m", StrCat(B, " x 1 x ", H, " x ", W, " float32 metres, 0 = no sample")},
        {"K", StrCat(B, " x 3 x 3 float32 intrinsics in pixels at ", H, " x ", W)},
        {"cam_to_world", StrCat(B, " x 4 x 4 float32 camera-to-world, metres")},
        {"state_volume", "state_volume of the previous call (initial_state() for the first frame)"},
        {"state_cam_to_world", StrCat(B, " x 4 x 4, the pose the state volume lives in")},
        {"state_valid", StrCat(B, " bool, per sample: false = run single-view (new sequence, lost pose)")}}},
      {"outputs",
       {{"depth_m", StrCat(B, " x 1 x ", H, " x ", W, " float32 metres")},
        {"confidence", StrCat(B, " x 1 x ", H, " x ", W, " float32 in [0, 1]")}}}};
  if (carries) {
    j["state_samples_shape"] = state_samples_shape;
    j["inputs"]["state_samples"] = "the carried sparse samples (depth m, age in frames) of the previous call";
  }
  return j.dump(2) + "\n";
}

TorchScriptMetadata TorchScriptMetadata::FromJson(const std::string& text, const std::string& source) {
  TorchScriptMetadata m;
  try {
    const json j = json::parse(text);
    RAYFUSION_CHECK(j.value("format", "") == "rayfusion-torchscript-step", source, ": not a rayfusion step export");
    m.model_name = j.at("model_name").get<std::string>();
    m.height_px = j.at("height_px").get<int64_t>();
    m.width_px = j.at("width_px").get<int64_t>();
    m.batch_size = j.at("batch_size").get<int64_t>();
    m.num_planes = j.at("num_planes").get<int64_t>();
    m.depth_min_m = j.at("depth_min_m").get<double>();
    m.depth_max_m = j.at("depth_max_m").get<double>();
    m.state_volume_shape = j.at("state_volume_shape").get<std::vector<int64_t>>();
    m.state_samples_shape = j.value("state_samples_shape", std::vector<int64_t>{});
    m.exported_at = j.value("exported_at", "");
  } catch (const json::exception& e) {
    Fail(source, ": bad ", kTorchScriptMetadataFile, ": ", e.what());
  }
  return m;
}

torch::jit::Module TraceStep(RayFusionModelImpl& model, const TorchScriptExportOptions& options,
                             TorchScriptMetadata* metadata) {
  const int64_t B = options.batch_size, H = options.height_px, W = options.width_px;
  RAYFUSION_CHECK(B >= 1, "export: batch size must be >= 1, got ", B);
  RAYFUSION_CHECK(H >= 4 && W >= 4, "export: height and width must be >= 4 pixels, got ", H, " x ", W);
  RAYFUSION_CHECK(model.options().pad_mode == "pad" || (H % 4 == 0 && W % 4 == 0), "export: ", H, " x ", W,
                  " pixels: height and width must be multiples of 4 with model.pad_mode=error");
  const bool was_training = model.is_training();
  model.eval();
  torch::NoGradGuard no_grad;
  const torch::Device device = ModuleDevice(model);
  const RayFusionModelOptions& mo = model.options();
  const StepInput example = ExampleFrame(B, H, W, 0, mo.depth_min_m, mo.depth_max_m, device);
  // The state's shape is whatever the model hands on (padded size / 4); take it from one eager step.
  const StepOutput first = model.Step(example, FusionState());
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat32).device(device);
  const std::vector<int64_t> state_shape = first.state.volume.sizes().vec();
  const bool carries = first.state.samples.defined();
  const std::vector<int64_t> samples_shape = carries ? first.state.samples.sizes().vec() : std::vector<int64_t>{};
  torch::jit::Stack inputs = {example.rgb,
                              example.sparse_depth_m,
                              example.K,
                              example.cam_to_world,
                              torch::zeros(state_shape, f32),
                              torch::eye(4, f32).unsqueeze(0).repeat({B, 1, 1}),
                              torch::zeros({B}, f32.dtype(torch::kBool))};
  if (carries) inputs.push_back(torch::zeros(samples_shape, f32));

  auto cu = std::make_shared<torch::jit::CompilationUnit>();
  torch::jit::Module module = MirrorModule(model, "RayFusionStep", cu);
  auto step = [&model, carries](torch::jit::Stack in) { return RunStep(model, in, carries); };
  std::shared_ptr<torch::jit::tracer::TracingState> tracing;
  try {
    tracing = torch::jit::tracer::trace(
                  inputs, step, [](const torch::autograd::Variable&) { return std::string(); }, /*strict=*/true,
                  /*force_outplace=*/false, &module, InputNames(carries))
                  .first;
  } catch (const std::exception& e) {
    if (torch::jit::tracer::isTracing()) torch::jit::tracer::abandon();
    if (was_training) model.train();
    Fail("export: tracing the step of '", model.Name(), "' at ", H, " x ", W, " failed: ", e.what());
  }
  std::shared_ptr<torch::jit::Graph> graph = tracing->graph;
  graph->inputs()[0]->setType(module.type());
  torch::jit::Function* forward = module._ivalue()->compilation_unit()->create_function(
      c10::QualifiedName(*module.type()->name(), "forward"), graph);
  module.type()->addMethod(forward);
  DefineInitialState(module, state_shape, samples_shape, B);
  module.eval();
  if (was_training) model.train();

  if (metadata) {
    metadata->model_name = model.Name();
    metadata->height_px = H;
    metadata->width_px = W;
    metadata->batch_size = B;
    metadata->num_planes = mo.num_planes;
    metadata->depth_min_m = mo.depth_min_m;
    metadata->depth_max_m = mo.depth_max_m;
    metadata->state_volume_shape = state_shape;
    metadata->state_samples_shape = samples_shape;
    metadata->exported_at = UtcNow();
  }
  return module;
}

TorchScriptMetadata ExportTorchScript(RayFusionModelImpl& model, const TorchScriptExportOptions& options,
                                      const std::string& config_yaml, const fs::path& path) {
  TorchScriptMetadata metadata;
  torch::jit::Module module = TraceStep(model, options, &metadata);

  // Self-check before writing: two frames (the second fuses the first's state) through the graph and the
  // eager model must agree, or an op the tracer did not see (a branch on data, a value read in C++) froze.
  {
    const bool was_training = model.is_training();
    model.eval();
    torch::NoGradGuard no_grad;
    const torch::Device device = ModuleDevice(model);
    c10::IValue traced_state = module.run_method("initial_state");
    FusionState eager_state;
    double worst = 0.0;
    for (int64_t t = 0; t < 2; ++t) {
      const StepInput in =
          ExampleFrame(options.batch_size, options.height_px, options.width_px, t + 1, metadata.depth_min_m,
                       metadata.depth_max_m, device);
      const StepOutput eager = model.Step(in, eager_state);
      std::vector<c10::IValue> args = {in.rgb, in.sparse_depth_m, in.K, in.cam_to_world};
      const auto& state = traced_state.toTupleRef().elements();
      args.insert(args.end(), state.begin(), state.end());
      const c10::IValue traced = module.forward(args);
      worst = std::max({worst, MaxAbsDiff(eager.depth_m, Element(traced, 0)),
                        MaxAbsDiff(eager.confidence, Element(traced, 1))});
      eager_state = eager.state;
      const auto& outputs = traced.toTupleRef().elements();
      traced_state = c10::ivalue::Tuple::create(std::vector<c10::IValue>(outputs.begin() + 2, outputs.end()));
    }
    if (was_training) model.train();
    spdlog::info("export: traced and eager steps differ by at most {:.3g} m over 2 frames", worst);
    RAYFUSION_CHECK(worst <= 1e-4, "export: the traced step of '", model.Name(), "' differs from the eager one by ",
                    worst, " (> 1e-4) over 2 frames: an op of the model is not visible to the tracer");
  }

  torch::jit::ExtraFilesMap extra = {{kTorchScriptMetadataFile, metadata.ToJson()},
                                     {kTorchScriptConfigFile, config_yaml}};
  AtomicWriteFile(path, [&](std::ostream& out) { module.save(out, extra); });
  return metadata;
}

TorchScriptModelImpl::TorchScriptModelImpl(const std::string& path) : path_(path) {
  RAYFUSION_CHECK(fs::is_regular_file(path), path, ": TorchScript file does not exist");
  torch::jit::ExtraFilesMap extra = {{kTorchScriptMetadataFile, ""}, {kTorchScriptConfigFile, ""}};
  try {
    module_ = torch::jit::load(path, torch::Device(torch::kCPU), extra);
  } catch (const c10::Error& e) {
    Fail(path, ": not a readable TorchScript file (truncated or foreign?): ", e.what_without_backtrace());
  }
  RAYFUSION_CHECK(!extra[kTorchScriptMetadataFile].empty(), path, ": no ", kTorchScriptMetadataFile,
                  " inside: not written by `rayfusion export`");
  metadata_ = TorchScriptMetadata::FromJson(extra[kTorchScriptMetadataFile], path);
  config_yaml_ = extra[kTorchScriptConfigFile];
  RAYFUSION_CHECK(module_.find_method("forward") && module_.find_method("initial_state"), path,
                  ": has no forward / initial_state method");
  module_.eval();
}

StepOutput TorchScriptModelImpl::Step(const StepInput& input, const FusionState& previous) {
  const TorchScriptMetadata& m = metadata_;
  RAYFUSION_CHECK(input.rgb.defined() && input.rgb.dim() == 4, path_, ": rgb must be B x 3 x H x W");
  const int64_t B = input.rgb.size(0), H = input.rgb.size(2), W = input.rgb.size(3);
  RAYFUSION_CHECK(H == m.height_px && W == m.width_px, path_, " was exported for ", m.height_px, " x ", m.width_px,
                  " (H x W) frames, this frame is ", H, " x ", W,
                  ": export again with --height ", H, " --width ", W, " (sizes are constants of a trace)");
  RAYFUSION_CHECK(B == m.batch_size, path_, " was exported for batches of ", m.batch_size, ", got ", B);
  torch::NoGradGuard no_grad;
  auto cpu = [](const torch::Tensor& t) { return t.to(torch::kCPU, torch::kFloat32).contiguous(); };
  std::vector<c10::IValue> args = {cpu(input.rgb), cpu(input.sparse_depth_m), cpu(input.K), cpu(input.cam_to_world)};
  const bool carries = !m.state_samples_shape.empty();
  if (previous.defined()) {
    args.push_back(cpu(previous.volume));
    args.push_back(cpu(previous.cam_to_world));
    args.push_back(previous.valid.defined() ? previous.valid.to(torch::kCPU, torch::kBool)
                                            : torch::ones({B}, torch::kBool));
    if (carries)
      args.push_back(previous.samples.defined() ? cpu(previous.samples) : torch::zeros(m.state_samples_shape));
  } else {
    for (const c10::IValue& v : module_.run_method("initial_state").toTupleRef().elements()) args.push_back(v);
  }
  const c10::IValue result = module_.forward(args);
  StepOutput out;
  out.depth_m = Element(result, 0);
  out.confidence = Element(result, 1);
  out.state.volume = Element(result, 2);
  out.state.cam_to_world = Element(result, 3);
  out.state.valid = Element(result, 4);
  if (carries) out.state.samples = Element(result, 5);
  return out;
}

std::map<std::string, int64_t> TorchScriptModelImpl::ParameterCounts() const {
  int64_t total = 0;
  for (const auto& p : module_.parameters()) total += p.numel();
  return {{"total", total}};
}

std::shared_ptr<TorchScriptModelImpl> LoadTorchScriptModel(const std::string& path) {
  return std::make_shared<TorchScriptModelImpl>(path);
}

}  // namespace rayfusion
