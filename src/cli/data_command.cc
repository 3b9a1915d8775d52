// `rayfusion data`: what a dataset reader reads, frame by frame (sizes, sparse counts, GT coverage and
// range, K, camera position, and a pose check: the previous frame's depth reprojected into this one), then
// the reader's notes (skipped frames, missing ground truth, split fallbacks, data.resize). Text or JSON.
// The dataset comes from BuildDataset, as in train / eval / infer, so sizes and K are what the model gets
// (after data.resize); the sparse count is that of the split's sparse policy (data.sparse.* for train,
// data.eval_sparse.* for val / test, as training and evaluation apply them), next to the reader's own.
#include <nlohmann/json.hpp>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <cstdio>
#include <iostream>
#include <memory>
#include <optional>

#include "cli/command.h"
#include "core/error.h"
#include "core/config.h"
#include "core/non_copyable.h"
#include "core/option_binder.h"
#include "core/system_info.h"
#include "data/data_options.h"
#include "data/sequence_dataset.h"
#include "data/sparse_sampler.h"
#include "geometry/projection.h"

namespace rayfusion::cli {

namespace {

struct FrameSummary {
  std::string sequence_id, frame_id;
  int64_t index = 0;
  int width = 0, height = 0;
  int64_t dataset_sparse_points = 0;       // the reader's own sparse map (ScanNet: none, 0)
  std::optional<int64_t> sparse_points;     // what the configured policy gives the model; unset: it failed
  bool has_gt = false;
  double gt_valid_fraction = 0, gt_min_m = 0, gt_max_m = 0;
  Intrinsics K;
  bool has_pose = false;
  cv::Vec3d position_m;
  // Median relative error of the previous frame's depth (GT, else sparse) reprojected into this frame.
  std::optional<double> reprojection_error;
  int64_t reprojection_compared = 0;
};

FrameSummary Summarise(const Frame& f, const Frame* previous) {
  FrameSummary s;
  s.sequence_id = f.sequence_id;
  s.frame_id = f.frame_id;
  s.index = f.index;
  s.width = f.width();
  s.height = f.height();
  s.dataset_sparse_points = f.sparse_depth_m.empty() ? 0 : cv::countNonZero(f.sparse_depth_m > 0);
  s.has_gt = !f.gt_depth_m.empty();
  if (s.has_gt) {
    const cv::Mat valid = f.gt_depth_m > 0;
    const int n = cv::countNonZero(valid);
    s.gt_valid_fraction = static_cast<double>(n) / static_cast<double>(f.gt_depth_m.total());
    if (n > 0) cv::minMaxLoc(f.gt_depth_m, &s.gt_min_m, &s.gt_max_m, nullptr, nullptr, valid);
  }
  s.K = f.K;
  s.has_pose = f.has_pose;
  s.position_m = f.cam_to_world.t();
  if (previous && previous->has_pose && f.has_pose) {
    const bool gt = !previous->gt_depth_m.empty() && !f.gt_depth_m.empty();
    const cv::Mat& a = gt ? previous->gt_depth_m : previous->sparse_depth_m;
    const cv::Mat& b = gt ? f.gt_depth_m : f.sparse_depth_m;
    const ReprojectionStats st = ReprojectDepth(a, previous->K, previous->cam_to_world, b, f.K, f.cam_to_world, gt ? 2 : 1);
    s.reprojection_compared = st.num_compared;
    if (st.num_compared > 0) s.reprojection_error = st.median_relative_error;
  }
  return s;
}

nlohmann::json ToJson(const FrameSummary& s) {
  nlohmann::json j = {{"sequence", s.sequence_id},
                      {"frame", s.frame_id},
                      {"index", s.index},
                      {"width", s.width},
                      {"height", s.height},
                      {"sparse_points", s.sparse_points ? nlohmann::json(*s.sparse_points) : nlohmann::json()},
                      {"dataset_sparse_points", s.dataset_sparse_points},
                      {"has_gt", s.has_gt},
                      {"K", {{"fx_px", s.K.fx_px}, {"fy_px", s.K.fy_px}, {"cx_px", s.K.cx_px}, {"cy_px", s.K.cy_px}}},
                      {"has_pose", s.has_pose},
                      {"camera_position_m", {s.position_m[0], s.position_m[1], s.position_m[2]}}};
  if (s.has_gt) {
    j["gt_valid_fraction"] = s.gt_valid_fraction;
    j["gt_min_m"] = s.gt_min_m;
    j["gt_max_m"] = s.gt_max_m;
  }
  j["reprojection_median_rel_error"] = s.reprojection_error ? nlohmann::json(*s.reprojection_error) : nlohmann::json();
  j["reprojection_compared"] = s.reprojection_compared;
  return j;
}

std::string ToText(const FrameSummary& s, SparsePolicy policy) {
  char buf[512];
  std::string gt = "gt: none";
  if (s.has_gt) {
    std::snprintf(buf, sizeof(buf), "gt_valid=%.1f%% gt=[%.3f, %.3f] m", 100.0 * s.gt_valid_fraction, s.gt_min_m, s.gt_max_m);
    gt = buf;
  }
  std::string reproj = "reproj_prev=-";
  if (s.reprojection_error) {
    std::snprintf(buf, sizeof(buf), "reproj_prev=%.4f (%lld px)", *s.reprojection_error,
                  static_cast<long long>(s.reprojection_compared));
    reproj = buf;
  }
  std::string pose = "pose: none";
  if (s.has_pose) {
    std::snprintf(buf, sizeof(buf), "cam=(%.3f, %.3f, %.3f) m", s.position_m[0], s.position_m[1], s.position_m[2]);
    pose = buf;
  }
  // "sparse=300 (policy random_points; dataset 0)": what the model gets, then what the reader holds.
  std::string sparse = s.sparse_points ? std::to_string(*s.sparse_points) : std::string("-");
  sparse += StrCat(" (policy ", SparsePolicyName(policy), s.sparse_points ? "" : " failed, see notes");
  sparse += policy == SparsePolicy::kDataset ? ")" : StrCat("; dataset ", s.dataset_sparse_points, ")");
  std::snprintf(buf, sizeof(buf), "%dx%d sparse=%s %s K=[fx %.2f fy %.2f cx %.2f cy %.2f]", s.width, s.height,
                sparse.c_str(), gt.c_str(), s.K.fx_px, s.K.fy_px, s.K.cx_px, s.K.cy_px);
  return StrCat(s.sequence_id, " ", s.frame_id, " [", s.index, "] ", buf, " ", pose, " ", reproj);
}

// With --json, stdout carries only the JSON document: log lines go to stderr meanwhile.
class LogToStderr : NonCopyable {
 public:
  LogToStderr() : previous_(spdlog::default_logger()) {
    auto logger = std::make_shared<spdlog::logger>("rayfusion_data_json",
                                                   std::make_shared<spdlog::sinks::stderr_color_sink_mt>());
    logger->set_level(previous_->level());
    spdlog::set_default_logger(logger);
  }
  ~LogToStderr() { spdlog::set_default_logger(previous_); }

 private:
  std::shared_ptr<spdlog::logger> previous_;
};

}  // namespace

void AddDataCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("data", "Print what a dataset reader reads, frame by frame");
  auto options = std::make_shared<ConfigOptions>();
  auto split = std::make_shared<std::string>("train");
  auto limit = std::make_shared<int64_t>(0);
  auto json = std::make_shared<bool>(false);
  AddConfigOptions(cmd, options.get());
  cmd->add_option("--split", *split, "split to read: train | val | test (default train)")
      ->check(CLI::IsMember({"train", "val", "test"}));
  cmd->add_option("--limit", *limit, "frames to read and print, over all sequences in order (0 = all)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_flag("--json", *json, "print one JSON object (dataset, sequences, frames, notes)");
  cmd->callback([options, split, limit, json]() {
    std::optional<LogToStderr> log_guard;
    if (*json) log_guard.emplace();
    const Config cfg = ResolveConfig(*options);
    const Split which = ParseSplit(*split);
    const std::unique_ptr<SequenceDataset> dataset = BuildDataset(cfg, which);
    // The sparse input as the model gets it: training's policy for train, evaluation's for val / test, seeded
    // by system.seed as evaluation is (training draws other points each epoch, as many of them).
    const SparseSampler sampler(SparseSamplerOptions::FromConfig(cfg, which != Split::kTrain));
    const uint64_t seed = ReadOptions<SystemOptions>(cfg).seed;
    const std::string root = ReadOptions<DataOptions>(cfg).root;
    const std::string policy_key = which == Split::kTrain ? "data.sparse.*" : "data.eval_sparse.*";
    std::string policy_error;  // the first frame the policy cannot be applied to

    nlohmann::json sequences = nlohmann::json::array();
    for (int64_t s = 0; s < dataset->NumSequences(); ++s)
      sequences.push_back({{"id", dataset->Sequence(s).id}, {"num_frames", dataset->Sequence(s).num_frames}});
    if (!*json) {
      std::cout << "dataset " << dataset->Name() << " (data.root=" << root << ", split " << *split
                << "): " << dataset->NumSequences() << " sequences, " << dataset->TotalFrames() << " frames\n";
      for (const auto& s : sequences)
        std::cout << "  sequence " << s["id"].get<std::string>() << ": " << s["num_frames"].get<int64_t>() << " frames\n";
      std::cout << "sparse input (" << policy_key << "): " << sampler.options().ToString() << "\n";
    }

    nlohmann::json frames = nlohmann::json::array();
    int64_t printed = 0;
    for (int64_t s = 0; s < dataset->NumSequences() && (*limit == 0 || printed < *limit); ++s) {
      std::optional<Frame> previous;
      for (int64_t i = 0; i < dataset->Sequence(s).num_frames && (*limit == 0 || printed < *limit); ++i, ++printed) {
        Frame f = dataset->LoadFrame(s, i);
        FrameSummary summary = Summarise(f, previous ? &*previous : nullptr);
        Frame sampled = f;  // Apply replaces sparse_depth_m; the reader's map stays for the pose check
        try {
          sampler.Apply(sampled, seed);
          summary.sparse_points = cv::countNonZero(sampled.sparse_depth_m > 0);
        } catch (const Error& e) {
          // Training and evaluation would stop here; this command shows the frames and says why.
          if (policy_error.empty()) policy_error = e.what();
        }
        if (*json) {
          frames.push_back(ToJson(summary));
        } else {
          std::cout << ToText(summary, sampler.options().policy) << "\n";
        }
        previous = std::move(f);
      }
    }

    std::vector<std::string> notes = dataset->Notes();
    if (!policy_error.empty())
      notes.push_back(StrCat("sparse policy (", policy_key, ") ", sampler.options().ToString(), " cannot be applied: ",
                             policy_error));
    if (*json) {
      const nlohmann::json out = {{"dataset", dataset->Name()},   {"root", root},
                                  {"split", *split},              {"num_sequences", dataset->NumSequences()},
                                  {"total_frames", dataset->TotalFrames()}, {"sequences", sequences},
                                  {"sparse_policy", SparsePolicyName(sampler.options().policy)},
                                  {"sparse_policy_description", sampler.options().ToString()},
                                  {"frames", frames},             {"notes", notes}};
      std::cout << out.dump(2) << "\n";
      return;
    }
    std::cout << "read " << printed << " of " << dataset->TotalFrames() << " frames\n";
    std::cout << "notes:" << (notes.empty() ? " none" : "") << "\n";
    for (const std::string& n : notes) std::cout << "  " << n << "\n";
  });
}

}  // namespace rayfusion::cli
