#include "data/tum_reader.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <tuple>

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "data/reader_io.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

// The benchmark's published pinhole intrinsics at 640x480 (fx, fy, cx, cy; distortion not modelled).
struct CameraPreset {
  const char* name;
  double fx, fy, cx, cy;
};
constexpr CameraPreset kPresets[] = {
    {"fr1", 517.3, 516.5, 318.6, 255.3},
    {"fr2", 520.9, 521.0, 325.1, 249.7},
    {"fr3", 535.4, 539.2, 320.1, 247.6},
    {"ros", 525.0, 525.0, 319.5, 239.5},
};
constexpr int kPresetWidth = 640, kPresetHeight = 480;
// A groundtruth quaternion is a rotation when its norm is 1 up to the rounding of its 4 printed decimals.
constexpr double kQuaternionNormTolerance = 1e-2;

// Timestamps are seconds since 1970 with microseconds (16 digits): long double keeps them exact enough
// that differences of a few milliseconds are not rounded.
long double ParseTimestamp(const std::string& token, const std::string& source) {
  char* end = nullptr;
  const long double t = std::strtold(token.c_str(), &end);
  RAYFUSION_CHECK(end == token.c_str() + token.size() && std::isfinite(static_cast<double>(t)), source, ": '", token,
                  "' is not a timestamp (seconds)");
  return t;
}

void CheckIncreasing(long double previous, long double t, int64_t index, const std::string& source,
                     const std::string& token) {
  RAYFUSION_CHECK(index == 0 || t > previous, source, ": timestamp ", token,
                  " is not after the previous line's: the lines must be in time order");
}

// One line of rgb.txt or depth.txt.
struct StampedFile {
  long double t = 0;
  std::string stamp;  // the timestamp as written
  fs::path file;      // relative to the sequence folder, as written
};

std::vector<StampedFile> ReadStampedFiles(const fs::path& list) {
  std::vector<StampedFile> out;
  for (const TextLine& line : ReadTextLines(list)) {
    const std::string source = StrCat(list.string(), ":", line.number);
    const std::vector<std::string> tokens = SplitWhitespace(line.text);
    RAYFUSION_CHECK(tokens.size() == 2, source, ": '", line.text, "' is not a 'timestamp filename' line");
    const long double t = ParseTimestamp(tokens[0], source);
    CheckIncreasing(out.empty() ? 0 : out.back().t, t, static_cast<int64_t>(out.size()), source, tokens[0]);
    out.push_back(StampedFile{t, tokens[0], tokens[1]});
  }
  return out;
}

// One line of groundtruth.txt; `invalid` says why it is not a pose (non-finite, not a unit quaternion).
struct GroundTruthEntry {
  long double t = 0;
  std::string stamp;
  cv::Vec3d position;
  cv::Vec4d quaternion;  // x y z w
  std::string source;    // "<file>:<line>"
  std::string invalid;
};

std::vector<GroundTruthEntry> ReadGroundTruth(const fs::path& path) {
  std::vector<GroundTruthEntry> out;
  for (const TextLine& line : ReadTextLines(path)) {
    GroundTruthEntry e;
    e.source = StrCat(path.string(), ":", line.number);
    const std::vector<double> v = ParseLineNumbers(line.text, e.source);
    RAYFUSION_CHECK(v.size() == 8, e.source, ": ", v.size(), " numbers; a groundtruth line is 'timestamp tx ty tz qx qy qz qw'");
    e.stamp = SplitWhitespace(line.text)[0];
    e.t = ParseTimestamp(e.stamp, e.source);
    CheckIncreasing(out.empty() ? 0 : out.back().t, e.t, static_cast<int64_t>(out.size()), e.source, e.stamp);
    e.position = cv::Vec3d(v[1], v[2], v[3]);
    e.quaternion = cv::Vec4d(v[4], v[5], v[6], v[7]);
    const double norm = cv::norm(e.quaternion);
    if (!std::all_of(v.begin() + 1, v.end(), [](double x) { return std::isfinite(x); }))
      e.invalid = "pose contains NaN or infinity";
    else if (std::abs(norm - 1.0) > kQuaternionNormTolerance)
      e.invalid = StrCat("quaternion norm ", norm, " is not 1: not a rotation");
    out.push_back(std::move(e));
  }
  return out;
}

// associate.py's matching: every (depth, colour) pair less than max_diff apart, closest first, each frame
// used once. Returns the colour index of each depth frame, -1 where none.
std::vector<int64_t> Associate(const std::vector<StampedFile>& depth, const std::vector<StampedFile>& rgb, double max_diff) {
  std::vector<std::tuple<double, size_t, size_t>> pairs;
  size_t first = 0;  // both lists increase, so the colour window only moves forward
  for (size_t i = 0; i < depth.size(); ++i) {
    while (first < rgb.size() && rgb[first].t <= depth[i].t - max_diff) ++first;
    for (size_t j = first; j < rgb.size() && rgb[j].t < depth[i].t + max_diff; ++j)
      pairs.emplace_back(static_cast<double>(std::fabs(rgb[j].t - depth[i].t)), i, j);
  }
  std::sort(pairs.begin(), pairs.end());
  std::vector<int64_t> rgb_of(depth.size(), -1);
  std::vector<bool> taken(rgb.size(), false);
  for (const auto& [diff, i, j] : pairs) {
    if (rgb_of[i] >= 0 || taken[j]) continue;
    rgb_of[i] = static_cast<int64_t>(j);
    taken[j] = true;
  }
  return rgb_of;
}

// Why depth frame `d` has no colour frame (for its skip reason).
std::string WhyUnpaired(const StampedFile& d, const std::vector<StampedFile>& rgb, const std::vector<int64_t>& rgb_of,
                        const std::vector<StampedFile>& depth, const fs::path& rgb_list, double max_diff) {
  const std::string head = StrCat(": no colour frame of ", rgb_list.string(), " within ", max_diff, " s (data.tum.max_time_diff_s)");
  if (rgb.empty()) return head;
  const auto after = std::lower_bound(rgb.begin(), rgb.end(), d.t, [](const StampedFile& r, long double t) { return r.t < t; });
  size_t nearest = after == rgb.end() ? rgb.size() - 1 : static_cast<size_t>(after - rgb.begin());
  if (nearest > 0 && std::fabs(rgb[nearest - 1].t - d.t) <= std::fabs(rgb[nearest].t - d.t)) --nearest;
  const double diff = static_cast<double>(std::fabs(rgb[nearest].t - d.t));
  std::string why = StrCat(head, ": the nearest, ", rgb[nearest].file.string(), ", is ", diff, " s away");
  for (size_t i = 0; i < depth.size(); ++i)
    if (rgb_of[i] == static_cast<int64_t>(nearest))
      why += StrCat(" and went to the depth frame ", depth[i].stamp, ", nearer to it");
  return why;
}

// Unit quaternion (x y z w) between a and b at fraction f (shortest arc).
cv::Vec4d Slerp(cv::Vec4d a, cv::Vec4d b, double f) {
  a /= cv::norm(a);
  b /= cv::norm(b);
  double dot = a.dot(b);
  if (dot < 0) {
    b = -b;
    dot = -dot;
  }
  if (dot > 0.9995) {  // nearly the same rotation: the normalised lerp is exact to rounding
    const cv::Vec4d q = a * (1 - f) + b * f;
    return q / cv::norm(q);
  }
  const double theta = std::acos(dot);
  return a * (std::sin((1 - f) * theta) / std::sin(theta)) + b * (std::sin(f * theta) / std::sin(theta));
}

Pose EntryPose(const cv::Vec3d& position, const cv::Vec4d& q, const std::string& source) {
  return Pose::FromQuaternion(q[0], q[1], q[2], q[3], position, source);
}

// The camera-to-world pose at time t from the groundtruth entries around it, or why there is none.
std::string InterpolatePose(const std::vector<GroundTruthEntry>& gt, const fs::path& gt_path, long double t,
                            double max_gap_s, Pose* pose) {
  const auto k = static_cast<size_t>(
      std::lower_bound(gt.begin(), gt.end(), t, [](const GroundTruthEntry& e, long double x) { return e.t < x; }) -
      gt.begin());
  if (k < gt.size() && gt[k].t == t) {
    if (!gt[k].invalid.empty()) return StrCat(": ", gt[k].source, ": invalid pose: ", gt[k].invalid);
    *pose = EntryPose(gt[k].position, gt[k].quaternion, gt[k].source);
    return std::string();
  }
  if (gt.empty()) return StrCat(": ", gt_path.string(), " holds no pose");
  if (k == 0 || k == gt.size())
    return StrCat(": no groundtruth pose around it (", gt_path.string(), " covers ", gt.front().stamp, " to ",
                  gt.back().stamp, ")");
  const GroundTruthEntry& a = gt[k - 1];
  const GroundTruthEntry& b = gt[k];
  const double gap = static_cast<double>(b.t - a.t);
  if (gap > max_gap_s)
    return StrCat(": the groundtruth poses around it (", a.source, " and ", b.source, ") are ", gap,
                  " s apart, more than data.tum.max_pose_gap_s=", max_gap_s);
  for (const GroundTruthEntry* e : {&a, &b})
    if (!e->invalid.empty()) return StrCat(": ", e->source, ": invalid pose: ", e->invalid);
  const double f = static_cast<double>((t - a.t) / (b.t - a.t));
  *pose = EntryPose(a.position * (1 - f) + b.position * f, Slerp(a.quaternion, b.quaternion, f), a.source);
  return std::string();
}

// The data.tum.* keys.
// The intrinsics of the sequence in `dir`, and where they came from (*source): a K file, a named camera, or
// the camera the folder's name gives (noted).
Intrinsics SequenceIntrinsics(const fs::path& dir, const std::string& id, const TumOptions& options,
                              std::string* source, DatasetIndex* index) {
  if (!options.k_file.empty()) {
    *source = StrCat("data.tum.k_file=", options.k_file);
    return ReadKTxt(options.k_file);
  }
  std::string camera = options.camera;
  if (camera == "auto") {
    for (const char* n : {"1", "2", "3"})
      if (id.find(StrCat("freiburg", n)) != std::string::npos) camera = StrCat("fr", n);
    RAYFUSION_CHECK(camera != "auto", dir.string(), ": the folder's name does not say which camera recorded it (no "
                    "'freiburg1', 'freiburg2' or 'freiburg3'): set data.tum.camera=fr1|fr2|fr3|ros or data.tum.k_file");
    index->Note(StrCat(index->Where(id), ": intrinsics of ", camera, " (data.tum.camera=auto, from the folder's name)"));
  }
  const auto* preset = std::find_if(std::begin(kPresets), std::end(kPresets),
                                    [&](const CameraPreset& p) { return camera == p.name; });
  RAYFUSION_CHECK(preset != std::end(kPresets), "data.tum.camera=", camera, ": not a TUM camera (fr1 | fr2 | fr3 | ros)");
  Intrinsics K;
  K.fx_px = preset->fx;
  K.fy_px = preset->fy;
  K.cx_px = preset->cx;
  K.cy_px = preset->cy;
  *source = StrCat("data.tum.camera=", camera);
  return K;
}

// Lists the sequence folder `dir` into `index`.
void ListSequence(const fs::path& dir, const TumOptions& options, DatasetIndex* index) {
  IndexedSequence seq;
  seq.info.id = FolderName(dir);
  seq.gt_units_per_metre = options.depth_units_per_metre;
  const Intrinsics K = SequenceIntrinsics(dir, seq.info.id, options, &seq.K_source, index);

  const fs::path rgb_list = dir / "rgb.txt", depth_list = dir / "depth.txt", gt_path = dir / "groundtruth.txt";
  CheckFileExists(depth_list, "TUM depth list (lines 'timestamp depth/<timestamp>.png')");
  const std::vector<StampedFile> rgb = ReadStampedFiles(rgb_list);
  const std::vector<StampedFile> depth = ReadStampedFiles(depth_list);
  RAYFUSION_CHECK(!depth.empty(), depth_list.string(), ": lists no depth frames");
  const std::vector<int64_t> rgb_of = Associate(depth, rgb, options.max_time_diff_s);
  std::vector<GroundTruthEntry> gt;
  const bool has_poses = fs::is_regular_file(gt_path);
  if (has_poses) {
    gt = ReadGroundTruth(gt_path);
  } else {
    index->Note(StrCat(index->Where(seq.info.id), ": no groundtruth.txt: has_pose = false, frames run single-view"));
  }

  std::vector<Pose> poses(depth.size());
  const FrameSelection sel = index->SelectFrames(static_cast<int64_t>(depth.size()), [&](int64_t i) {
    const StampedFile& d = depth[static_cast<size_t>(i)];
    const std::string name = StrCat((dir / d.file).string(), " (t=", d.stamp, ")");
    std::string why = WhyMissing(dir / d.file, "depth image");
    if (!why.empty()) return why;
    const int64_t j = rgb_of[static_cast<size_t>(i)];
    if (j < 0) return name + WhyUnpaired(d, rgb, rgb_of, depth, rgb_list, options.max_time_diff_s);
    why = WhyMissing(dir / rgb[static_cast<size_t>(j)].file, StrCat("colour image of ", name));
    if (!why.empty() || !has_poses) return why;
    why = InterpolatePose(gt, gt_path, d.t, options.max_pose_gap_s, &poses[static_cast<size_t>(i)]);
    return why.empty() ? why : name + why;
  });
  for (int64_t i : sel.kept) {
    const StampedFile& d = depth[static_cast<size_t>(i)];
    IndexedFrame f;
    f.id = d.stamp;
    f.gt_depth = dir / d.file;
    f.rgb = dir / rgb[static_cast<size_t>(rgb_of[static_cast<size_t>(i)])].file;
    f.K = K;
    f.cam_to_world = poses[static_cast<size_t>(i)];
    f.has_pose = has_poses;
    seq.frames.push_back(std::move(f));
  }
  index->AddSequence(std::move(seq), sel, [&](IndexedSequence& s) {
    s.depth_size = ReadPngSize(s.frames.front().gt_depth);
    RAYFUSION_CHECK(!options.k_file.empty() || s.depth_size == cv::Size(kPresetWidth, kPresetHeight),
                    s.frames.front().gt_depth.string(), " is ", s.depth_size.width, "x", s.depth_size.height, " but ",
                    s.K_source, " gives the intrinsics of 640x480 images: give the K of these images with data.tum.k_file");
  });
}

}  // namespace

// Decodes one indexed frame: depth (uint16, the sequence's size) and the colour registered to it.
void LoadTumImages(const IndexedSequence& sequence, const IndexedFrame& frame, Frame* f) {
  const cv::Mat raw_depth = ReadDepthImage(frame.gt_depth);
  RAYFUSION_CHECK(raw_depth.type() == CV_16UC1, frame.gt_depth.string(), ": TUM depth must be a uint16 png (value / ",
                  sequence.gt_units_per_metre, " = metres)");
  RAYFUSION_CHECK(raw_depth.size() == sequence.depth_size, frame.gt_depth.string(), " is ", raw_depth.cols, "x",
                  raw_depth.rows, " but the sequence's depth (", sequence.frames.front().gt_depth.string(), ", ",
                  sequence.K_source, ") is ", sequence.depth_size.width, "x", sequence.depth_size.height);
  raw_depth.convertTo(f->gt_depth_m, CV_32F, 1.0 / sequence.gt_units_per_metre);
  // Depth is registered to colour: one size, one K.
  f->rgb = ReadRgbImageOfSize(frame.rgb, f->gt_depth_m.size(), frame.gt_depth);
}

void TumOptions::Bind(OptionBinder& b) {
  b.Choice("data.tum.camera", &camera,
           "TUM RGB-D intrinsics at 640x480 (the benchmark's published pinhole values, depth registered to colour): "
           "fr1 (517.3, 516.5, 318.6, 255.3) | fr2 (520.9, 521.0, 325.1, 249.7) | fr3 (535.4, 539.2, 320.1, 247.6) | "
           "ros (525, 525, 319.5, 239.5) | auto (from 'freiburg1/2/3' in the sequence folder's name); fx fy cx cy in pixels",
           {"auto", "fr1", "fr2", "fr3", "ros"});
  b.Str("data.tum.k_file", &k_file,
        "TUM: a K.txt (3x3, pixels, at the images' resolution; relative to the working directory) used instead of "
        "data.tum.camera (leave that at auto)");
  b.Real("data.tum.max_time_diff_s", &max_time_diff_s,
         "TUM: a depth frame is paired with the colour frame of nearest timestamp within this many seconds "
         "(one-to-one, as the benchmark's associate.py; its default 0.02 s)", 1e-6, 10.0);
  b.Real("data.tum.max_pose_gap_s", &max_pose_gap_s,
         "TUM: the two groundtruth.txt poses around a depth timestamp may be at most this many seconds apart for the "
         "pose to be interpolated (else the frame is skipped)", 1e-6, 1e6);
  b.Real("data.tum.depth_scale", &depth_units_per_metre, "TUM: depth png value per metre (the benchmark: 5000)", 1e-6, kUnbounded);
}

DatasetIndex ListTum(const Config& cfg, Split split) {
  DatasetIndex index("tum", "sequence", ReaderOptions::FromConfig(cfg, split));
  const ReaderOptions& opt = index.options();
  const TumOptions options = ReadOptions<TumOptions>(cfg);
  RAYFUSION_CHECK(options.k_file.empty() || options.camera == "auto", "data.tum.k_file=", options.k_file,
                  " and data.tum.camera=", options.camera,
                  " both give the intrinsics: set one (data.tum.camera=auto with a K file)");
  index.Root("TUM sequence folder");

  std::vector<fs::path> dirs;
  if (fs::is_regular_file(opt.root / "rgb.txt")) {
    dirs.push_back(opt.root);
  } else {
    std::vector<std::string> available;
    for (const fs::path& d : ListDirectories(opt.root))
      if (fs::is_regular_file(d / "rgb.txt")) available.push_back(d.filename().string());
    RAYFUSION_CHECK(!available.empty(), (opt.root / "rgb.txt").string(),
                    ": missing, nor does any sub-folder hold one; a TUM sequence folder holds rgb.txt, depth.txt and "
                    "groundtruth.txt (data.root)");
    for (const std::string& name : index.SplitSequences(available, "sequence", opt.root, [&](const std::string& id) {
           return fs::is_regular_file(opt.root / id / "rgb.txt") ? std::string()
                                                                  : StrCat((opt.root / id / "rgb.txt").string(), " does not exist");
         }))
      dirs.push_back(opt.root / name);
  }
  dirs.resize(index.SequencesToList(dirs.size()));
  for (const fs::path& d : dirs) ListSequence(d, options, &index);
  index.CheckNotEmpty(StrCat(opt.root.string(), ": no TUM sequence with usable frames"));
  return index;
}

}  // namespace rayfusion
