// The built-in synthetic RGB-D videos: procedural rooms (an axis-aligned box with textured walls, floor
// and ceiling, plus boxes, spheres and cylinders) rendered by ray casting along smooth camera paths,
// with Lambertian shading from a fixed point light. Depth is exact (z in the camera frame), poses are
// exact, so reprojection between frames agrees to the depth quantisation (1 mm). Written in the ScanNet
// export layout, so the scannet reader loads it:
//   DIR/scans/<scene>/color/<i>.jpg, depth/<i>.png (uint16 mm), pose/<i>.txt (4x4 camera-to-world),
//   intrinsic/intrinsic_{color,depth}.txt, extrinsic_{color,depth}.txt (4x4), DIR/scannetv2_{train,val,test}.txt
// World frame: z up, the room spans [0, size_x] x [0, size_y] x [0, size_z] metres.
#pragma once

#include <opencv2/core.hpp>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "data/sequence_dataset.h"
#include "geometry/intrinsics.h"
#include "geometry/pose.h"

namespace rayfusion {

class Config;
class OptionBinder;

struct SyntheticOptions {
  int64_t num_train_sequences = 8;
  int64_t num_val_sequences = 1;
  int64_t num_test_sequences = 2;
  int64_t frames_per_sequence = 40;
  int height_px = 240;
  int width_px = 320;
  double hfov_deg = 70.0;    // horizontal field of view
  double step_m = 0.05;      // camera travel between consecutive frames
  double room_min_m = 3.0;   // room sides drawn uniformly in [room_min_m, room_max_m]
  double room_max_m = 6.0;
  int64_t num_objects = 8;   // boxes, spheres and cylinders per room
  uint64_t seed = 7;

  // synthetic.* (core/option_binder.h)
  void Bind(OptionBinder& b);
  // A stable text of every option that changes the output (stored per scene to make re-runs resumable).
  std::string Fingerprint() const;
};

enum class TexturePattern { kChecker, kStripes, kNoise };

struct SyntheticMaterial {
  TexturePattern pattern = TexturePattern::kChecker;
  cv::Vec3d color_a{0.8, 0.8, 0.8};  // linear RGB in [0, 1]
  cv::Vec3d color_b{0.2, 0.2, 0.2};
  double cell_m = 0.3;               // checker cell / stripe period / noise lattice spacing
  int stripe_axis = 0;               // 0 x, 1 y, 2 z
  cv::Vec3d offset_m{0, 0, 0};       // texture-space offset (keeps cell borders off the faces)
  uint64_t noise_seed = 0;

  cv::Vec3d Albedo(const cv::Vec3d& point_m) const;
};

enum class SyntheticShape { kBox, kSphere, kCylinder };

struct SyntheticObject {
  SyntheticShape shape = SyntheticShape::kBox;
  cv::Vec3d min_m{0, 0, 0}, max_m{0, 0, 0};  // box: corners; cylinder: bounds (vertical axis)
  cv::Vec3d centre_m{0, 0, 0};               // sphere / cylinder (x, y of the axis)
  double radius_m = 0.0;                     // sphere / cylinder
  int material = 0;                          // index into SyntheticScene::materials
};

struct SyntheticScene {
  std::string id;                     // synth_train_000, ...
  cv::Vec3d room_size_m{4, 4, 3};
  std::vector<SyntheticMaterial> materials;  // 0..5: floor, ceiling, walls x-, x+, y-, y+; then objects'
  std::vector<SyntheticObject> objects;
  cv::Vec3d light_m{2, 2, 2.8};       // point light position
  std::vector<Pose> cam_to_world;     // one pose per frame
};

// The procedural scene `index` of `split`, deterministic from options.seed.
SyntheticScene MakeSyntheticScene(const SyntheticOptions& options, Split split, int64_t index);

// Pinhole intrinsics from hfov_deg and the image size (square pixels, centre of the image).
Intrinsics SyntheticIntrinsics(const SyntheticOptions& options);

// Ray casts one frame: rgb CV_8UC3 (RGB order), depth CV_32F metres (z in the camera frame).
// Rows are rendered in parallel (at::parallel_for).
void RenderSyntheticFrame(const SyntheticScene& scene, const Intrinsics& K, const Pose& cam_to_world, int width_px,
                          int height_px, cv::Mat* rgb, cv::Mat* depth_m);

struct SyntheticReport {
  int64_t scenes_written = 0;
  int64_t scenes_skipped = 0;  // already complete with the same options
  int64_t frames_written = 0;
  double seconds = 0.0;
};

// Renders every split into `output_dir` (ScanNet layout). Every file is written atomically; a scene is
// complete once its marker (scans/<scene>/synthetic_scene.txt, holding the options' fingerprint) exists,
// and re-running with the same options skips complete scenes.
SyntheticReport GenerateSyntheticDataset(const SyntheticOptions& options, const std::filesystem::path& output_dir);

// "synth_train_003"
std::string SyntheticSceneId(Split split, int64_t index);

}  // namespace rayfusion
