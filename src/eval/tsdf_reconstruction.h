// 3D reconstruction metrics (the paper's ScanNetV2 table): depth maps of a sequence are fused into a TSDF
// (Open3D's ScalableTSDFVolume), a triangle mesh is extracted by marching cubes, and the mesh fused from
// predicted depth is compared with the mesh fused from ground-truth depth as in the NeuralRecon / Atlas /
// TransformerFusion evaluation.
//
// Open3D is an optional dependency (CMake option RAYFUSION_WITH_OPEN3D): this header exposes plain types
// only, so no translation unit that includes <torch/torch.h> ever sees Open3D's Eigen / fmt headers. Built
// without Open3D, everything here except Open3DAvailable / Open3DVersion throws rayfusion::Error saying so.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "core/non_copyable.h"
#include "data/frame.h"
#include "geometry/intrinsics.h"
#include "geometry/pose.h"

namespace rayfusion {

class OptionBinder;

// Whether this build has Open3D, and its version ("0.16.1"; empty without it).
bool Open3DAvailable();
std::string Open3DVersion();
// The message of every call that needs Open3D in a build without it.
std::string Open3DMissingMessage();

struct TsdfOptions {
  double voxel_size_m = 0.04;        // TSDF voxel edge, metres
  double truncation_m = 0.12;        // signed-distance truncation, metres
  double max_depth_m = 3.0;          // depths beyond this (and <= 0) are not integrated, metres
  double fscore_threshold_m = 0.05;  // distance under which a point counts as matched, metres (paper: 5 cm)
  double downsample_m = 0.02;        // voxel grid the mesh vertices are thinned on before comparing, metres (0 = none)
  // SequenceReconstructions only: integrate the prediction only where the frame's GT depth is valid, so
  // that surfaces GT never saw (sensor holes, out-of-range areas) do not count against precision.
  bool mask_pred_to_gt = false;
  // eval.reconstruction.* but enabled and save_meshes (eval/evaluation_run.h; core/option_binder.h).
  void Bind(OptionBinder& b);
  // Throws naming `source` when a size is not positive or truncation < voxel size.
  void Validate(const std::string& source) const;
};

// A triangle mesh in world coordinates (metres); colours in [0, 1] (empty when the mesh has none).
struct TriangleMeshData {
  std::vector<cv::Vec3d> vertices;
  std::vector<cv::Vec3d> colors;
  std::vector<cv::Vec3i> triangles;
};

// Writes `mesh` as a binary .ply, atomically (temporary file in the same folder, then a rename).
void WriteMeshPly(const std::filesystem::path& path, const TriangleMeshData& mesh);

// Depth maps integrated one by one into a colour TSDF volume.
class TsdfFusion : NonCopyable {
 public:
  explicit TsdfFusion(const TsdfOptions& options);
  ~TsdfFusion();

  // depth_m: CV_32F metres, 0 = none; rgb: CV_8UC3 in RGB order of the same size, or empty (grey mesh).
  // K in pixels at that resolution; cam_to_world in metres. Throws naming the problem on a size or type
  // mismatch.
  void Integrate(const cv::Mat& rgb, const cv::Mat& depth_m, const Intrinsics& K, const Pose& cam_to_world);
  int64_t frames() const { return frames_; }
  // Marching cubes on the volume (empty mesh when nothing was integrated or every depth was invalid).
  TriangleMeshData ExtractMesh() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  TsdfOptions options_;
  int64_t frames_ = 0;
};

// Distances between the vertices of two meshes (after thinning on a `downsample_m` grid). Conventions
// (NeuralRecon's eval_mesh): accuracy = mean distance from each predicted point to the nearest GT point,
// completeness = mean distance from each GT point to the nearest predicted point, chamfer = (accuracy +
// completeness) / 2, precision = fraction of predicted points closer than the threshold to GT, recall =
// fraction of GT points closer than the threshold to the prediction, F = 2PR / (P + R).
struct ReconstructionMetrics {
  double accuracy_m = 0.0;
  double completeness_m = 0.0;
  double chamfer_m = 0.0;
  double precision = 0.0;
  double recall = 0.0;
  double fscore = 0.0;
  int64_t pred_points = 0;  // compared points (after thinning)
  int64_t gt_points = 0;
  int64_t pred_vertices = 0;  // mesh vertices (before thinning)
  int64_t gt_vertices = 0;
};

// An empty prediction is a result, not an error: precision = recall = F = 0 and the three distances are
// +infinity (nothing was reconstructed). An empty GT mesh is an error (there is nothing to score against).
ReconstructionMetrics CompareMeshes(const TriangleMeshData& pred, const TriangleMeshData& gt, const TsdfOptions& options);

// One sequence's result in SequenceReconstructions.
struct SequenceReconstruction {
  std::string sequence_id;
  int64_t frames_integrated = 0;    // frames with a valid pose (their prediction, and their GT where present)
  int64_t frames_without_pose = 0;  // skipped: a TSDF needs the camera pose
  int64_t frames_without_gt = 0;    // prediction integrated (unmasked), no GT depth to integrate
  ReconstructionMetrics metrics;
  std::string error;                // why the sequence could not be scored (then `metrics` is unset)
  std::filesystem::path pred_mesh, gt_mesh;  // written meshes (empty when not saved)
  double time_s = 0.0;              // integration, extraction, comparison and writing
};

// Fuses a stream of frames sequence by sequence (frames of one sequence must arrive together, in order,
// as SequenceEvaluator delivers them): the predicted depth and the GT depth of every frame with a valid
// pose go into two TSDF volumes; when the sequence changes (or at Finish) both meshes are extracted,
// compared and, when `mesh_dir` is not empty, written as <mesh_dir>/<sequence>_pred.ply and _gt.ply
// ('/' in sequence ids becomes '_').
class SequenceReconstructions {
 public:
  SequenceReconstructions(const TsdfOptions& options, std::filesystem::path mesh_dir);
  ~SequenceReconstructions();
  void AddFrame(const Frame& frame, const cv::Mat& pred_depth_m);
  // Closes the last sequence and returns every sequence's result, in the order they arrived.
  const std::vector<SequenceReconstruction>& Finish();

 private:
  void CloseSequence();
  TsdfOptions options_;
  std::filesystem::path mesh_dir_;
  std::vector<SequenceReconstruction> done_;
  std::unique_ptr<SequenceReconstruction> current_;
  std::unique_ptr<TsdfFusion> pred_, gt_;
};

// Mean of the scored sequences' metrics (sequences with an error are left out; counts are summed).
ReconstructionMetrics MeanReconstructionMetrics(const std::vector<SequenceReconstruction>& sequences);

}  // namespace rayfusion
