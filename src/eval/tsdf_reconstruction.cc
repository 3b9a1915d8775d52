// Compiled without the torch precompiled header (see src/eval/CMakeLists.txt): Open3D's headers stay here.
#include "eval/tsdf_reconstruction.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <numeric>
#include <system_error>
#include <unistd.h>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/option_binder.h"

#ifdef RAYFUSION_HAVE_OPEN3D
#include <open3d/Open3DConfig.h>
#include <open3d/geometry/Image.h>
#include <open3d/geometry/PointCloud.h>
#include <open3d/geometry/RGBDImage.h>
#include <open3d/geometry/TriangleMesh.h>
#include <open3d/io/TriangleMeshIO.h>
#include <open3d/pipelines/integration/ScalableTSDFVolume.h>
#include <open3d/utility/Logging.h>
#endif

namespace rayfusion {

namespace fs = std::filesystem;

bool Open3DAvailable() {
#ifdef RAYFUSION_HAVE_OPEN3D
  return true;
#else
  return false;
#endif
}

std::string Open3DVersion() {
#ifdef RAYFUSION_HAVE_OPEN3D
  return OPEN3D_VERSION;
#else
  return "";
#endif
}

std::string Open3DMissingMessage() {
  return "3D reconstruction metrics need Open3D, but this build has none: built without Open3D; install "
         "libopen3d-dev and reconfigure (cmake -DRAYFUSION_WITH_OPEN3D=ON)";
}

void TsdfOptions::Bind(OptionBinder& b) {
  b.Real("eval.reconstruction.voxel_size_m", &voxel_size_m, "TSDF voxel size, metres", 1e-3, 10.0);
  b.Real("eval.reconstruction.truncation_m", &truncation_m, "TSDF truncation distance, metres (at least the voxel size)", 1e-3, 100.0);
  b.Real("eval.reconstruction.max_depth_m", &max_depth_m, "depths beyond this are not integrated (pred and GT alike), metres", 1e-3, 1e6);
  b.Real("eval.reconstruction.fscore_threshold_m", &fscore_threshold_m, "distance threshold of precision / recall / F-score, metres (paper: 5 cm)", 1e-4, 10.0);
  b.Real("eval.reconstruction.downsample_m", &downsample_m,
         "mesh vertices are thinned on a voxel grid of this size before the comparison, metres (NeuralRecon: 2 cm; 0 = none)", 0.0, 10.0);
  b.Bool("eval.reconstruction.mask_pred_to_gt", &mask_pred_to_gt,
         "integrate the completed depth only where the frame's GT depth is valid (surfaces GT never saw then do not "
         "lower precision); false = the whole completed depth map, as a user would fuse it");
}

void TsdfOptions::Validate(const std::string& source) const {
  RAYFUSION_CHECK(voxel_size_m > 0 && max_depth_m > 0 && fscore_threshold_m > 0 && downsample_m >= 0,
                  source, ": voxel_size_m, max_depth_m and fscore_threshold_m must be > 0 and downsample_m >= 0");
  // Marching cubes needs the zero crossing inside the band: a band narrower than a voxel leaves holes.
  RAYFUSION_CHECK(truncation_m >= voxel_size_m, source, ".truncation_m (", truncation_m,
                  " m) must be at least voxel_size_m (", voxel_size_m, " m)");
}

#ifdef RAYFUSION_HAVE_OPEN3D

namespace o3d = open3d;

namespace {

// Open3D logs warnings (e.g. an empty extraction) on stdout by itself; our callers report what matters.
void QuietOpen3D() {
  static const bool once = [] {
    o3d::utility::SetVerbosityLevel(o3d::utility::VerbosityLevel::Error);
    return true;
  }();
  (void)once;
}

std::shared_ptr<o3d::geometry::TriangleMesh> ToOpen3D(const TriangleMeshData& mesh) {
  auto out = std::make_shared<o3d::geometry::TriangleMesh>();
  out->vertices_.reserve(mesh.vertices.size());
  for (const auto& v : mesh.vertices) out->vertices_.emplace_back(v[0], v[1], v[2]);
  for (const auto& c : mesh.colors) out->vertex_colors_.emplace_back(c[0], c[1], c[2]);
  for (const auto& t : mesh.triangles) out->triangles_.emplace_back(t[0], t[1], t[2]);
  return out;
}

o3d::geometry::PointCloud VerticesAsCloud(const TriangleMeshData& mesh, double downsample_m) {
  o3d::geometry::PointCloud cloud;
  cloud.points_.reserve(mesh.vertices.size());
  for (const auto& v : mesh.vertices) cloud.points_.emplace_back(v[0], v[1], v[2]);
  if (downsample_m > 0 && !cloud.points_.empty()) return *cloud.VoxelDownSample(downsample_m);
  return cloud;
}

}  // namespace

struct TsdfFusion::Impl {
  explicit Impl(const TsdfOptions& o)
      : volume(o.voxel_size_m, o.truncation_m, o3d::pipelines::integration::TSDFVolumeColorType::RGB8) {}
  o3d::pipelines::integration::ScalableTSDFVolume volume;
};

TsdfFusion::TsdfFusion(const TsdfOptions& options) : options_(options) {
  options_.Validate("TsdfOptions");
  QuietOpen3D();
  impl_ = std::make_unique<Impl>(options_);
}

TsdfFusion::~TsdfFusion() = default;

void TsdfFusion::Integrate(const cv::Mat& rgb, const cv::Mat& depth_m, const Intrinsics& K, const Pose& cam_to_world) {
  RAYFUSION_CHECK(!depth_m.empty() && depth_m.type() == CV_32FC1, "TsdfFusion::Integrate: depth must be CV_32F metres, got type ",
                  depth_m.type(), (depth_m.empty() ? " (empty)" : ""));
  RAYFUSION_CHECK(rgb.empty() || (rgb.type() == CV_8UC3 && rgb.size() == depth_m.size()),
                  "TsdfFusion::Integrate: rgb must be CV_8UC3 of the depth's size ", depth_m.cols, "x", depth_m.rows,
                  ", got ", rgb.cols, "x", rgb.rows, " of type ", rgb.type());
  K.Validate("TsdfFusion::Integrate");
  const int w = depth_m.cols, h = depth_m.rows;
  o3d::geometry::RGBDImage rgbd;
  rgbd.depth_.Prepare(w, h, 1, 4);
  rgbd.color_.Prepare(w, h, 3, 1);
  for (int y = 0; y < h; ++y) {
    const float* d = depth_m.ptr<float>(y);
    float* out = rgbd.depth_.PointerAt<float>(0, y);
    for (int x = 0; x < w; ++x) {
      const float z = d[x];
      out[x] = (std::isfinite(z) && z > 0.f && z <= options_.max_depth_m) ? z : 0.f;
    }
    uint8_t* c = rgbd.color_.data_.data() + static_cast<size_t>(y) * w * 3;
    if (rgb.empty()) {
      std::fill(c, c + w * 3, uint8_t{160});
    } else {
      std::copy(rgb.ptr<uint8_t>(y), rgb.ptr<uint8_t>(y) + w * 3, c);
    }
  }
  const o3d::camera::PinholeCameraIntrinsic intrinsic(w, h, K.fx_px, K.fy_px, K.cx_px, K.cy_px);
  // Open3D takes the extrinsic as world-to-camera.
  const cv::Matx44d world_to_cam = cam_to_world.Inverse().Matrix();
  Eigen::Matrix4d extrinsic;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) extrinsic(r, c) = world_to_cam(r, c);
  try {
    impl_->volume.Integrate(rgbd, intrinsic, extrinsic);
  } catch (const std::exception& e) {
    Fail("TsdfFusion::Integrate: Open3D refused the frame: ", e.what());
  }
  ++frames_;
}

TriangleMeshData TsdfFusion::ExtractMesh() const {
  TriangleMeshData out;
  if (frames_ == 0) return out;
  const auto mesh = impl_->volume.ExtractTriangleMesh();
  out.vertices.reserve(mesh->vertices_.size());
  for (const auto& v : mesh->vertices_) out.vertices.emplace_back(v.x(), v.y(), v.z());
  for (const auto& c : mesh->vertex_colors_) out.colors.emplace_back(c.x(), c.y(), c.z());
  for (const auto& t : mesh->triangles_) out.triangles.emplace_back(t.x(), t.y(), t.z());
  return out;
}

void WriteMeshPly(const fs::path& path, const TriangleMeshData& mesh) {
  QuietOpen3D();
  RAYFUSION_CHECK(path.extension() == ".ply", "WriteMeshPly: '", path.string(), "' must end in .ply");
  // Open3D writes to a file name of its own: a PendingFile's temporary name (ending in .ply too, since Open3D
  // picks the format from the extension), renamed over `path` once complete.
  PendingFile file(path);
  const auto o3d_mesh = ToOpen3D(mesh);
  const bool ok = o3d::io::WriteTriangleMesh(file.temp_path().string(), *o3d_mesh, /*write_ascii=*/false, /*compressed=*/false,
                                             /*write_vertex_normals=*/false, /*write_vertex_colors=*/!mesh.colors.empty(),
                                             /*write_triangle_uvs=*/false);
  if (!ok) file.FailWith("Open3D failed to write the mesh");
  file.Commit();
}

ReconstructionMetrics CompareMeshes(const TriangleMeshData& pred, const TriangleMeshData& gt, const TsdfOptions& options) {
  options.Validate("CompareMeshes");
  RAYFUSION_CHECK(!gt.vertices.empty(),
                  "CompareMeshes: the ground-truth mesh is empty (no frame with a pose and valid GT depth within max_depth_m?)");
  ReconstructionMetrics m;
  m.pred_vertices = static_cast<int64_t>(pred.vertices.size());
  m.gt_vertices = static_cast<int64_t>(gt.vertices.size());
  auto pred_cloud = VerticesAsCloud(pred, options.downsample_m);
  auto gt_cloud = VerticesAsCloud(gt, options.downsample_m);
  m.pred_points = static_cast<int64_t>(pred_cloud.points_.size());
  m.gt_points = static_cast<int64_t>(gt_cloud.points_.size());
  if (pred_cloud.points_.empty()) {
    const double inf = std::numeric_limits<double>::infinity();
    m.accuracy_m = m.completeness_m = m.chamfer_m = inf;
    return m;  // precision = recall = F = 0
  }
  const std::vector<double> pred_to_gt = pred_cloud.ComputePointCloudDistance(gt_cloud);
  const std::vector<double> gt_to_pred = gt_cloud.ComputePointCloudDistance(pred_cloud);
  auto mean = [](const std::vector<double>& v) { return std::accumulate(v.begin(), v.end(), 0.0) / v.size(); };
  auto fraction_below = [&](const std::vector<double>& v) {
    const auto n = std::count_if(v.begin(), v.end(), [&](double d) { return d < options.fscore_threshold_m; });
    return static_cast<double>(n) / v.size();
  };
  m.accuracy_m = mean(pred_to_gt);
  m.completeness_m = mean(gt_to_pred);
  m.chamfer_m = 0.5 * (m.accuracy_m + m.completeness_m);
  m.precision = fraction_below(pred_to_gt);
  m.recall = fraction_below(gt_to_pred);
  m.fscore = m.precision + m.recall > 0 ? 2 * m.precision * m.recall / (m.precision + m.recall) : 0.0;
  return m;
}

#else  // !RAYFUSION_HAVE_OPEN3D

struct TsdfFusion::Impl {};

TsdfFusion::TsdfFusion(const TsdfOptions& options) : options_(options) { Fail(Open3DMissingMessage()); }
TsdfFusion::~TsdfFusion() = default;
void TsdfFusion::Integrate(const cv::Mat&, const cv::Mat&, const Intrinsics&, const Pose&) { Fail(Open3DMissingMessage()); }
TriangleMeshData TsdfFusion::ExtractMesh() const { Fail(Open3DMissingMessage()); }
void WriteMeshPly(const fs::path&, const TriangleMeshData&) { Fail(Open3DMissingMessage()); }
ReconstructionMetrics CompareMeshes(const TriangleMeshData&, const TriangleMeshData&, const TsdfOptions&) {
  Fail(Open3DMissingMessage());
}

#endif  // RAYFUSION_HAVE_OPEN3D

SequenceReconstructions::SequenceReconstructions(const TsdfOptions& options, fs::path mesh_dir)
    : options_(options), mesh_dir_(std::move(mesh_dir)) {
  RAYFUSION_CHECK(Open3DAvailable(), Open3DMissingMessage());
  options_.Validate("eval.reconstruction");
}

SequenceReconstructions::~SequenceReconstructions() = default;

void SequenceReconstructions::AddFrame(const Frame& frame, const cv::Mat& pred_depth_m) {
  if (!current_ || current_->sequence_id != frame.sequence_id) {
    CloseSequence();
    current_ = std::make_unique<SequenceReconstruction>();
    current_->sequence_id = frame.sequence_id;
    pred_ = std::make_unique<TsdfFusion>(options_);
    gt_ = std::make_unique<TsdfFusion>(options_);
  }
  if (!frame.has_pose) {
    ++current_->frames_without_pose;
    return;
  }
  const auto start = std::chrono::steady_clock::now();
  if (options_.mask_pred_to_gt && !frame.gt_depth_m.empty()) {
    RAYFUSION_CHECK(frame.gt_depth_m.size() == pred_depth_m.size(), "reconstruction: frame ", frame.sequence_id, "/",
                    frame.frame_id, ": GT depth ", frame.gt_depth_m.cols, "x", frame.gt_depth_m.rows,
                    " and prediction ", pred_depth_m.cols, "x", pred_depth_m.rows, " differ in size");
    cv::Mat masked = pred_depth_m.clone();
    masked.setTo(0, frame.gt_depth_m <= 0);
    pred_->Integrate(frame.rgb, masked, frame.K, frame.cam_to_world);
  } else {
    pred_->Integrate(frame.rgb, pred_depth_m, frame.K, frame.cam_to_world);
  }
  if (frame.gt_depth_m.empty()) {
    ++current_->frames_without_gt;
  } else {
    gt_->Integrate(frame.rgb, frame.gt_depth_m, frame.K, frame.cam_to_world);
  }
  ++current_->frames_integrated;
  current_->time_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

void SequenceReconstructions::CloseSequence() {
  if (!current_) return;
  SequenceReconstruction& r = *current_;
  const auto start = std::chrono::steady_clock::now();
  if (r.frames_integrated == 0) {
    r.error = StrCat("no frame with a valid camera pose (", r.frames_without_pose, " without one)");
  } else if (gt_->frames() == 0) {
    r.error = "no ground-truth depth to fuse";
  } else {
    const TriangleMeshData pred = pred_->ExtractMesh();
    const TriangleMeshData gt = gt_->ExtractMesh();
    if (gt.vertices.empty()) {
      r.error = StrCat("the ground-truth mesh is empty (no valid GT depth within max_depth_m = ", options_.max_depth_m, " m)");
    } else {
      r.metrics = CompareMeshes(pred, gt, options_);
    }
    if (!mesh_dir_.empty()) {
      std::string safe = r.sequence_id;
      std::replace(safe.begin(), safe.end(), '/', '_');
      r.pred_mesh = mesh_dir_ / (safe + "_pred.ply");
      r.gt_mesh = mesh_dir_ / (safe + "_gt.ply");
      WriteMeshPly(r.pred_mesh, pred);
      WriteMeshPly(r.gt_mesh, gt);
    }
  }
  r.time_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  done_.push_back(std::move(r));
  current_.reset();
  pred_.reset();
  gt_.reset();
}

const std::vector<SequenceReconstruction>& SequenceReconstructions::Finish() {
  CloseSequence();
  return done_;
}

ReconstructionMetrics MeanReconstructionMetrics(const std::vector<SequenceReconstruction>& sequences) {
  ReconstructionMetrics mean;
  int64_t n = 0;
  for (const auto& s : sequences) {
    if (!s.error.empty()) continue;
    const ReconstructionMetrics& m = s.metrics;
    mean.accuracy_m += m.accuracy_m;
    mean.completeness_m += m.completeness_m;
    mean.chamfer_m += m.chamfer_m;
    mean.precision += m.precision;
    mean.recall += m.recall;
    mean.fscore += m.fscore;
    mean.pred_points += m.pred_points;
    mean.gt_points += m.gt_points;
    mean.pred_vertices += m.pred_vertices;
    mean.gt_vertices += m.gt_vertices;
    ++n;
  }
  if (n == 0) {
    const double nan = std::numeric_limits<double>::quiet_NaN();
    mean.accuracy_m = mean.completeness_m = mean.chamfer_m = mean.precision = mean.recall = mean.fscore = nan;
    return mean;
  }
  for (double* v : {&mean.accuracy_m, &mean.completeness_m, &mean.chamfer_m, &mean.precision, &mean.recall, &mean.fscore})
    *v /= n;
  return mean;
}

}  // namespace rayfusion
