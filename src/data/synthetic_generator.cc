#include "data/synthetic_generator.h"

#include <ATen/Parallel.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <optional>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/option_binder.h"
#include "data/seeded_random.h"

namespace rayfusion {

namespace fs = std::filesystem;

void SyntheticOptions::Bind(OptionBinder& b) {
  b.Int("synthetic.num_train_sequences", &num_train_sequences, "procedural rooms written to the train split", 0, 100000);
  b.Int("synthetic.num_test_sequences", &num_test_sequences, "procedural rooms (different scenes) written to the test split", 0, 100000);
  b.Int("synthetic.num_val_sequences", &num_val_sequences, "procedural rooms written to the val split", 0, 100000);
  b.Int("synthetic.frames_per_sequence", &frames_per_sequence, "frames rendered per room", 1, 100000);
  b.Int("synthetic.height", &height_px, "rendered image height in pixels", 16, 10000);
  b.Int("synthetic.width", &width_px, "rendered image width in pixels", 16, 10000);
  b.Real("synthetic.hfov_deg", &hfov_deg, "horizontal field of view in degrees", 10.0, 170.0);
  b.Real("synthetic.step_m", &step_m, "camera travel between consecutive frames in metres", 0.0, 10.0);
  b.Real("synthetic.room_min_m", &room_min_m, "smallest room side in metres", 1.0, 100.0);
  b.Real("synthetic.room_max_m", &room_max_m, "largest room side in metres", 1.0, 100.0);
  b.Int("synthetic.num_objects", &num_objects, "boxes, spheres and cylinders placed per room", 0, 1000);
  b.Int("synthetic.seed", &seed, "seed of the scene and trajectory generator", 0, 4294967295.0);
  RAYFUSION_CHECK(room_min_m <= room_max_m, "synthetic.room_min_m (", room_min_m,
                  ") must not exceed synthetic.room_max_m (", room_max_m, ")");
}

std::string SyntheticOptions::Fingerprint() const {
  // Split counts are left out: adding scenes must not invalidate the ones already rendered.
  return StrCat("rayfusion synthetic scene v1\nframes_per_sequence ", frames_per_sequence, "\nsize_px ", width_px, " ",
                height_px, "\nhfov_deg ", hfov_deg, "\nstep_m ", step_m, "\nroom_m ", room_min_m, " ", room_max_m,
                "\nnum_objects ", num_objects, "\nseed ", seed, "\n");
}

std::string SyntheticSceneId(Split split, int64_t index) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "synth_%s_%03lld", SplitName(split), static_cast<long long>(index));
  return buffer;
}

// ---------------------------------------------------------------------------------------------------
// Textures

namespace {

double Smooth(double t) { return t * t * (3 - 2 * t); }

double LatticeValue(uint64_t seed, int64_t x, int64_t y, int64_t z) {
  uint64_t h = MixSeed(MixSeed(MixSeed(seed, static_cast<uint64_t>(x)), static_cast<uint64_t>(y)), static_cast<uint64_t>(z));
  return static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0);
}

// Trilinear value noise in [0, 1] with smoothstep weights.
double ValueNoise(uint64_t seed, const cv::Vec3d& p) {
  const double fx = std::floor(p[0]), fy = std::floor(p[1]), fz = std::floor(p[2]);
  const int64_t x = static_cast<int64_t>(fx), y = static_cast<int64_t>(fy), z = static_cast<int64_t>(fz);
  const double tx = Smooth(p[0] - fx), ty = Smooth(p[1] - fy), tz = Smooth(p[2] - fz);
  double result = 0;
  for (int dz = 0; dz < 2; ++dz)
    for (int dy = 0; dy < 2; ++dy)
      for (int dx = 0; dx < 2; ++dx) {
        const double w = (dx ? tx : 1 - tx) * (dy ? ty : 1 - ty) * (dz ? tz : 1 - tz);
        result += w * LatticeValue(seed, x + dx, y + dy, z + dz);
      }
  return result;
}

}  // namespace

cv::Vec3d SyntheticMaterial::Albedo(const cv::Vec3d& point_m) const {
  const cv::Vec3d p = (point_m + offset_m) * (1.0 / cell_m);
  double mix = 0;
  switch (pattern) {
    case TexturePattern::kChecker:
      mix = static_cast<double>((static_cast<int64_t>(std::floor(p[0])) + static_cast<int64_t>(std::floor(p[1])) +
                                 static_cast<int64_t>(std::floor(p[2]))) & 1);
      break;
    case TexturePattern::kStripes: mix = std::sin(2 * M_PI * p[stripe_axis]) > 0 ? 1.0 : 0.0; break;
    case TexturePattern::kNoise:
      mix = std::clamp(0.65 * ValueNoise(noise_seed, p) + 0.35 * ValueNoise(noise_seed + 1, p * 4.0), 0.0, 1.0);
      break;
  }
  return color_a * (1 - mix) + color_b * mix;
}

// ---------------------------------------------------------------------------------------------------
// Scene and trajectory

namespace {

cv::Vec3d RandomColor(SplitMix64& rng) { return {rng.Uniform(0.1, 0.95), rng.Uniform(0.1, 0.95), rng.Uniform(0.1, 0.95)}; }

double Luminance(const cv::Vec3d& c) { return 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]; }

SyntheticMaterial RandomMaterial(SplitMix64& rng, double min_cell_m, double max_cell_m) {
  SyntheticMaterial m;
  m.pattern = static_cast<TexturePattern>(rng.Below(3));
  m.color_a = RandomColor(rng);
  m.color_b = RandomColor(rng);
  // Enough contrast that texture edges are visible in RGB.
  if (std::abs(Luminance(m.color_a) - Luminance(m.color_b)) < 0.25) {
    const double shift = Luminance(m.color_a) > 0.5 ? -0.45 : 0.45;
    for (int c = 0; c < 3; ++c) m.color_b[c] = std::clamp(m.color_a[c] + shift, 0.03, 0.97);
  }
  m.cell_m = rng.Uniform(min_cell_m, max_cell_m);
  m.stripe_axis = static_cast<int>(rng.Below(3));
  m.offset_m = {rng.Uniform(0, m.cell_m), rng.Uniform(0, m.cell_m), rng.Uniform(0, m.cell_m)};
  m.noise_seed = rng.Next();
  return m;
}

uint64_t SplitCode(Split split) {
  switch (split) {
    case Split::kTrain: return 0x7121A1ULL;
    case Split::kVal: return 0x7A1ULL;
    case Split::kTest: return 0x7E57ULL;
  }
  return 0;
}

// Camera-to-world pose of a camera at `position` looking along yaw / pitch (radians, z up). OpenCV
// camera axes: x right, y down, z forward.
Pose LookPose(const cv::Vec3d& position, double yaw_rad, double pitch_rad) {
  const cv::Vec3d forward(std::cos(pitch_rad) * std::cos(yaw_rad), std::cos(pitch_rad) * std::sin(yaw_rad),
                          std::sin(pitch_rad));
  const cv::Vec3d right = cv::normalize(forward.cross(cv::Vec3d(0, 0, 1)));
  const cv::Vec3d down = forward.cross(right);
  const cv::Matx33d R(right[0], down[0], forward[0], right[1], down[1], forward[1], right[2], down[2], forward[2]);
  return Pose(R, position);
}

struct Ellipse {
  cv::Vec2d centre, radii;
  cv::Vec2d At(double phi) const { return {centre[0] + radii[0] * std::cos(phi), centre[1] + radii[1] * std::sin(phi)}; }
  double Speed(double phi) const { return std::hypot(radii[0] * std::sin(phi), radii[1] * std::cos(phi)); }
  // Distance from `p` to the curve (dense sampling: the curve is smooth and small).
  double Distance(const cv::Vec2d& p) const {
    double best = std::numeric_limits<double>::max();
    for (int i = 0; i < 720; ++i) best = std::min(best, cv::norm(p - At(2 * M_PI * i / 720)));
    return best;
  }
};

}  // namespace

namespace {

// The camera path: an ellipse around the room's centre, a quarter of the room from the walls, walked step_m
// per frame with a gentle yaw sway, pitch nod and height bob.
void AddCameraPath(const SyntheticOptions& options, const Ellipse& path, const cv::Vec3d& size, SplitMix64& rng,
                   SyntheticScene& scene) {
  const double eye_height_m = std::min(rng.Uniform(1.2, 1.7), size[2] - 0.4);
  const double direction = rng.Uniform() < 0.5 ? -1.0 : 1.0;
  double phi = rng.Uniform(0, 2 * M_PI);
  const double yaw_phase = rng.Uniform(0, 2 * M_PI), pitch_phase = rng.Uniform(0, 2 * M_PI);
  const double height_phase = rng.Uniform(0, 2 * M_PI);
  const double yaw_amplitude = rng.Uniform(0.15, 0.4);
  const double inward_rad = rng.Uniform(0.4, 0.9);
  for (int64_t i = 0; i < options.frames_per_sequence; ++i) {
    const double travelled_m = i * options.step_m;
    const cv::Vec2d xy = path.At(phi);
    const cv::Vec3d position(xy[0], xy[1], eye_height_m + 0.08 * std::sin(travelled_m / 0.9 + height_phase));
    // Heading along the tangent, turned towards the room's centre (which lies on the left of the tangent
    // for counter-clockwise travel) so the view spans the room, with a gentle yaw sway and pitch nod.
    const cv::Vec2d tangent(-path.radii[0] * std::sin(phi) * direction, path.radii[1] * std::cos(phi) * direction);
    const double heading = std::atan2(tangent[1], tangent[0]);
    const double yaw = heading + direction * inward_rad + yaw_amplitude * std::sin(travelled_m / 1.7 + yaw_phase);
    const double pitch = -0.12 + 0.08 * std::sin(travelled_m / 1.3 + pitch_phase);
    scene.cam_to_world.push_back(LookPose(position, yaw, pitch));
    // Advance by step_m of arc length (sub-steps: the speed varies along an ellipse).
    for (int s = 0; s < 8; ++s) phi += direction * (options.step_m / 8) / std::max(path.Speed(phi), 1e-6);
  }
}

// One attempt at placing a random object on the floor plan, clear of the camera path by `clearance_m`;
// none when it does not fit there.
std::optional<SyntheticObject> TryPlaceObject(const Ellipse& path, const cv::Vec3d& size, double clearance_m,
                                              SplitMix64& rng) {
  SyntheticObject obj;
  obj.shape = static_cast<SyntheticShape>(rng.Below(3));
  double footprint_m = 0;  // radius of a circle holding the object's footprint
  double half_x = 0, half_y = 0, height = 0;
  switch (obj.shape) {
    case SyntheticShape::kBox:
      half_x = rng.Uniform(0.15, 0.6);
      half_y = rng.Uniform(0.15, 0.6);
      height = rng.Uniform(0.3, std::min(2.0, size[2] - 0.2));
      footprint_m = std::hypot(half_x, half_y);
      break;
    case SyntheticShape::kSphere:
      obj.radius_m = rng.Uniform(0.15, 0.55);
      footprint_m = obj.radius_m;
      break;
    case SyntheticShape::kCylinder:
      obj.radius_m = rng.Uniform(0.12, 0.45);
      height = rng.Uniform(0.4, std::min(2.2, size[2] - 0.2));
      footprint_m = obj.radius_m;
      break;
  }
  if (2 * footprint_m + 0.1 >= std::min(size[0], size[1])) return std::nullopt;
  const cv::Vec2d xy(rng.Uniform(footprint_m + 0.05, size[0] - footprint_m - 0.05),
                     rng.Uniform(footprint_m + 0.05, size[1] - footprint_m - 0.05));
  if (path.Distance(xy) < footprint_m + clearance_m) return std::nullopt;
  switch (obj.shape) {
    case SyntheticShape::kBox:
      obj.min_m = {xy[0] - half_x, xy[1] - half_y, 0.0};
      obj.max_m = {xy[0] + half_x, xy[1] + half_y, height};
      break;
    case SyntheticShape::kSphere: {
      // On the floor or floating, below the ceiling.
      const double z = rng.Uniform() < 0.5 ? obj.radius_m : rng.Uniform(obj.radius_m, size[2] - obj.radius_m);
      obj.centre_m = {xy[0], xy[1], z};
      break;
    }
    case SyntheticShape::kCylinder:
      obj.centre_m = {xy[0], xy[1], 0.0};
      obj.min_m = {xy[0] - obj.radius_m, xy[1] - obj.radius_m, 0.0};
      obj.max_m = {xy[0] + obj.radius_m, xy[1] + obj.radius_m, height};
      break;
  }
  return obj;
}

}  // namespace

SyntheticScene MakeSyntheticScene(const SyntheticOptions& options, Split split, int64_t index) {
  SplitMix64 rng(MixSeed(MixSeed(options.seed, SplitCode(split)), static_cast<uint64_t>(index)));
  SyntheticScene scene;
  scene.id = SyntheticSceneId(split, index);
  const cv::Vec3d size(rng.Uniform(options.room_min_m, options.room_max_m),
                       rng.Uniform(options.room_min_m, options.room_max_m),
                       rng.Uniform(options.room_min_m, options.room_max_m));
  scene.room_size_m = size;
  for (int face = 0; face < 6; ++face) scene.materials.push_back(RandomMaterial(rng, 0.2, 0.8));
  scene.light_m = {size[0] * rng.Uniform(0.3, 0.7), size[1] * rng.Uniform(0.3, 0.7), size[2] - 0.1};

  const Ellipse path{{size[0] / 2, size[1] / 2}, {size[0] * 0.25, size[1] * 0.25}};
  AddCameraPath(options, path, size, rng, scene);

  // Objects, kept clear of the camera path (so the camera is never inside or against one).
  const double clearance_m = 0.45;
  int64_t rejected = 0;
  for (int64_t k = 0; k < options.num_objects; ++k) {
    std::optional<SyntheticObject> obj;
    for (int attempt = 0; attempt < 200 && !obj; ++attempt) obj = TryPlaceObject(path, size, clearance_m, rng);
    if (!obj) {
      ++rejected;
      continue;
    }
    obj->material = static_cast<int>(scene.materials.size());
    scene.materials.push_back(RandomMaterial(rng, 0.05, 0.3));
    scene.objects.push_back(*obj);
  }
  if (rejected > 0)
    spdlog::debug("synthetic {}: {} of {} objects found no free place away from the camera path", scene.id, rejected,
                  options.num_objects);
  return scene;
}

Intrinsics SyntheticIntrinsics(const SyntheticOptions& options) {
  Intrinsics K;
  K.fx_px = options.width_px / (2.0 * std::tan(options.hfov_deg * M_PI / 360.0));
  K.fy_px = K.fx_px;
  // Pixel centres at integer coordinates: the image spans [-0.5, W - 0.5].
  K.cx_px = (options.width_px - 1) / 2.0;
  K.cy_px = (options.height_px - 1) / 2.0;
  return K;
}

// ---------------------------------------------------------------------------------------------------
// Ray casting

namespace {

constexpr double kEpsilon = 1e-9;

struct Hit {
  double t = std::numeric_limits<double>::infinity();  // ray parameter = depth (the ray has z_cam = 1)
  cv::Vec3d normal{0, 0, 1};
  int material = -1;
};

// The ray from inside the room to the face it leaves through.
void IntersectRoom(const cv::Vec3d& size, const cv::Vec3d& o, const cv::Vec3d& d, Hit* hit) {
  for (int axis = 0; axis < 3; ++axis) {
    if (std::abs(d[axis]) < kEpsilon) continue;
    const bool positive = d[axis] > 0;
    const double t = ((positive ? size[axis] : 0.0) - o[axis]) / d[axis];
    if (t > 0 && t < hit->t) {
      hit->t = t;
      hit->normal = cv::Vec3d(0, 0, 0);
      hit->normal[axis] = positive ? -1.0 : 1.0;
      // Face materials: 0 floor, 1 ceiling, 2 x-, 3 x+, 4 y-, 5 y+.
      hit->material = axis == 2 ? (positive ? 1 : 0) : 2 + 2 * axis + (positive ? 1 : 0);
    }
  }
}

void IntersectBox(const cv::Vec3d& lo, const cv::Vec3d& hi, int material, const cv::Vec3d& o, const cv::Vec3d& d,
                  Hit* hit) {
  double t_near = -std::numeric_limits<double>::infinity(), t_far = std::numeric_limits<double>::infinity();
  int near_axis = -1;
  for (int axis = 0; axis < 3; ++axis) {
    if (std::abs(d[axis]) < kEpsilon) {
      if (o[axis] < lo[axis] || o[axis] > hi[axis]) return;
      continue;
    }
    double t0 = (lo[axis] - o[axis]) / d[axis], t1 = (hi[axis] - o[axis]) / d[axis];
    if (t0 > t1) std::swap(t0, t1);
    if (t0 > t_near) {
      t_near = t0;
      near_axis = axis;
    }
    t_far = std::min(t_far, t1);
    if (t_near > t_far) return;
  }
  if (near_axis < 0 || t_near <= 0 || t_near >= hit->t) return;
  hit->t = t_near;
  hit->normal = cv::Vec3d(0, 0, 0);
  hit->normal[near_axis] = d[near_axis] > 0 ? -1.0 : 1.0;
  hit->material = material;
}

void IntersectSphere(const cv::Vec3d& c, double r, int material, const cv::Vec3d& o, const cv::Vec3d& d, Hit* hit) {
  const cv::Vec3d oc = o - c;
  const double a = d.dot(d), b = 2 * d.dot(oc), cc = oc.dot(oc) - r * r;
  const double disc = b * b - 4 * a * cc;
  if (disc < 0) return;
  const double t = (-b - std::sqrt(disc)) / (2 * a);
  if (t <= 0 || t >= hit->t) return;
  hit->t = t;
  hit->normal = (o + t * d - c) * (1.0 / r);
  hit->material = material;
}

// Vertical cylinder with axis through (c.x, c.y), from z0 to z1, closed by caps.
void IntersectCylinder(const cv::Vec3d& c, double r, double z0, double z1, int material, const cv::Vec3d& o,
                       const cv::Vec3d& d, Hit* hit) {
  const double ox = o[0] - c[0], oy = o[1] - c[1];
  const double a = d[0] * d[0] + d[1] * d[1];
  if (a > kEpsilon) {
    const double b = 2 * (ox * d[0] + oy * d[1]), cc = ox * ox + oy * oy - r * r;
    const double disc = b * b - 4 * a * cc;
    if (disc >= 0) {
      const double t = (-b - std::sqrt(disc)) / (2 * a);
      const double z = o[2] + t * d[2];
      if (t > 0 && t < hit->t && z >= z0 && z <= z1) {
        hit->t = t;
        hit->normal = cv::Vec3d((ox + t * d[0]) / r, (oy + t * d[1]) / r, 0);
        hit->material = material;
      }
    }
  }
  if (std::abs(d[2]) > kEpsilon) {
    for (const double zc : {z0, z1}) {
      const double t = (zc - o[2]) / d[2];
      if (t <= 0 || t >= hit->t) continue;
      const double px = ox + t * d[0], py = oy + t * d[1];
      if (px * px + py * py > r * r) continue;
      hit->t = t;
      hit->normal = cv::Vec3d(0, 0, zc == z1 ? 1.0 : -1.0);
      hit->material = material;
    }
  }
}

}  // namespace

void RenderSyntheticFrame(const SyntheticScene& scene, const Intrinsics& K, const Pose& cam_to_world, int width_px,
                          int height_px, cv::Mat* rgb, cv::Mat* depth_m) {
  rgb->create(height_px, width_px, CV_8UC3);
  depth_m->create(height_px, width_px, CV_32F);
  const cv::Matx33d& R = cam_to_world.R();
  const cv::Vec3d o = cam_to_world.t();
  at::parallel_for(0, height_px, 8, [&](int64_t row_begin, int64_t row_end) {
    for (int64_t v = row_begin; v < row_end; ++v) {
      cv::Vec3b* rgb_row = rgb->ptr<cv::Vec3b>(static_cast<int>(v));
      float* depth_row = depth_m->ptr<float>(static_cast<int>(v));
      for (int u = 0; u < width_px; ++u) {
        // Direction with unit z in the camera frame, so the hit parameter is the depth itself.
        const cv::Vec3d d = R * cv::Vec3d((u - K.cx_px) / K.fx_px, (v - K.cy_px) / K.fy_px, 1.0);
        Hit hit;
        IntersectRoom(scene.room_size_m, o, d, &hit);
        for (const SyntheticObject& obj : scene.objects) {
          switch (obj.shape) {
            case SyntheticShape::kBox: IntersectBox(obj.min_m, obj.max_m, obj.material, o, d, &hit); break;
            case SyntheticShape::kSphere: IntersectSphere(obj.centre_m, obj.radius_m, obj.material, o, d, &hit); break;
            case SyntheticShape::kCylinder:
              IntersectCylinder(obj.centre_m, obj.radius_m, obj.min_m[2], obj.max_m[2], obj.material, o, d, &hit);
              break;
          }
        }
        if (hit.material < 0) {  // only possible for a camera outside the room
          depth_row[u] = 0.0f;
          rgb_row[u] = cv::Vec3b(0, 0, 0);
          continue;
        }
        const cv::Vec3d p = o + hit.t * d;
        cv::Vec3d n = hit.normal;
        if (n.dot(d) > 0) n = -n;
        const cv::Vec3d to_light = cv::normalize(scene.light_m - p);
        const double shade = 0.3 + 0.7 * std::max(0.0, n.dot(to_light));
        const cv::Vec3d c = scene.materials[hit.material].Albedo(p) * shade;
        rgb_row[u] = cv::Vec3b(cv::saturate_cast<uchar>(255.0 * c[0]), cv::saturate_cast<uchar>(255.0 * c[1]),
                               cv::saturate_cast<uchar>(255.0 * c[2]));
        depth_row[u] = static_cast<float>(hit.t);
      }
    }
  });
}

// ---------------------------------------------------------------------------------------------------
// Writing the ScanNet layout

namespace {

std::string MatrixText(const cv::Matx44d& M) {
  std::string text;
  char buffer[64];
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) {
      std::snprintf(buffer, sizeof(buffer), "%.9g%s", M(r, c), c == 3 ? "\n" : " ");
      text += buffer;
    }
  }
  return text;
}

void WriteImage(const fs::path& path, const cv::Mat& image, const std::vector<int>& params) {
  std::vector<uchar> bytes;
  RAYFUSION_CHECK(cv::imencode(path.extension().string(), image, bytes, params), "cannot encode ", path);
  AtomicWriteFile(path, std::string(bytes.begin(), bytes.end()));
}

void WriteScene(const SyntheticOptions& options, const SyntheticScene& scene, const fs::path& scene_dir) {
  // A scene left half-written by an interrupted run (or rendered with other options) is redone from scratch.
  for (const char* sub : {"color", "depth", "pose", "intrinsic"}) fs::remove_all(scene_dir / sub);
  for (const char* sub : {"color", "depth", "pose", "intrinsic"}) EnsureDirectory(scene_dir / sub);
  const Intrinsics K = SyntheticIntrinsics(options);
  cv::Matx44d K4 = cv::Matx44d::eye();
  K4(0, 0) = K.fx_px;
  K4(1, 1) = K.fy_px;
  K4(0, 2) = K.cx_px;
  K4(1, 2) = K.cy_px;
  AtomicWriteFile(scene_dir / "intrinsic" / "intrinsic_color.txt", MatrixText(K4));
  AtomicWriteFile(scene_dir / "intrinsic" / "intrinsic_depth.txt", MatrixText(K4));
  AtomicWriteFile(scene_dir / "intrinsic" / "extrinsic_color.txt", MatrixText(cv::Matx44d::eye()));
  AtomicWriteFile(scene_dir / "intrinsic" / "extrinsic_depth.txt", MatrixText(cv::Matx44d::eye()));
  cv::Mat rgb, depth_m, bgr, depth_mm;
  for (size_t i = 0; i < scene.cam_to_world.size(); ++i) {
    const Pose& pose = scene.cam_to_world[i];
    RenderSyntheticFrame(scene, K, pose, options.width_px, options.height_px, &rgb, &depth_m);
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    depth_m.convertTo(depth_mm, CV_16U, 1000.0);  // rounds and saturates at 65.535 m
    const std::string stem = std::to_string(i);
    WriteImage(scene_dir / "color" / (stem + ".jpg"), bgr, {cv::IMWRITE_JPEG_QUALITY, 95});
    WriteImage(scene_dir / "depth" / (stem + ".png"), depth_mm, {});
    AtomicWriteFile(scene_dir / "pose" / (stem + ".txt"), MatrixText(pose.Matrix()));
  }
}

}  // namespace

SyntheticReport GenerateSyntheticDataset(const SyntheticOptions& options, const fs::path& output_dir) {
  RAYFUSION_CHECK(options.room_min_m <= options.room_max_m, "synthetic.room_min_m (", options.room_min_m,
                  ") must not exceed synthetic.room_max_m (", options.room_max_m, ")");
  const auto start = std::chrono::steady_clock::now();
  SyntheticReport report;
  EnsureDirectory(output_dir / "scans");
  const std::string fingerprint = options.Fingerprint();
  const std::pair<Split, int64_t> splits[] = {{Split::kTrain, options.num_train_sequences},
                                              {Split::kVal, options.num_val_sequences},
                                              {Split::kTest, options.num_test_sequences}};
  const int64_t total = options.num_train_sequences + options.num_val_sequences + options.num_test_sequences;
  int64_t done = 0;
  for (const auto& [split, count] : splits) {
    std::string split_text;
    for (int64_t i = 0; i < count; ++i) {
      const std::string id = SyntheticSceneId(split, i);
      split_text += id + "\n";
      ++done;
      const fs::path scene_dir = output_dir / "scans" / id;
      const fs::path marker = scene_dir / "synthetic_scene.txt";
      if (fs::exists(marker) && ReadTextFile(marker) == fingerprint) {
        ++report.scenes_skipped;
        spdlog::info("synthetic [{}/{}] {}: complete, skipped", done, total, id);
        continue;
      }
      const auto scene_start = std::chrono::steady_clock::now();
      fs::remove(marker);
      const SyntheticScene scene = MakeSyntheticScene(options, split, i);
      WriteScene(options, scene, scene_dir);
      AtomicWriteFile(marker, fingerprint);  // last: the scene is complete
      ++report.scenes_written;
      report.frames_written += static_cast<int64_t>(scene.cam_to_world.size());
      spdlog::info("synthetic [{}/{}] {}: {} frames, room {:.2f} x {:.2f} x {:.2f} m, {} objects, {:.2f} s", done, total,
                   id, scene.cam_to_world.size(), scene.room_size_m[0], scene.room_size_m[1], scene.room_size_m[2],
                   scene.objects.size(),
                   std::chrono::duration<double>(std::chrono::steady_clock::now() - scene_start).count());
    }
    AtomicWriteFile(output_dir / (std::string("scannetv2_") + SplitName(split) + ".txt"), split_text);
  }
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return report;
}

}  // namespace rayfusion
