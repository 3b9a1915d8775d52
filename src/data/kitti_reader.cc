#include "data/kitti_reader.h"

#include <cctype>
#include <cmath>
#include <map>
#include <sstream>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
#include "core/option_binder.h"
#include "data/reader_io.h"

namespace rayfusion {

namespace fs = std::filesystem;

namespace {

constexpr double kKittiDepthUnitsPerMetre = 256.0;
constexpr double kEarthRadiusM = 6378137.0;  // pykitti's Mercator radius
constexpr int kOxtsValues = 30;

// "key: v1 v2 ..." lines of a KITTI calibration file; lines whose values are not all numbers (calib_time)
// are left out.
std::map<std::string, std::vector<double>> ReadCalibFile(const fs::path& path) {
  std::map<std::string, std::vector<double>> out;
  std::istringstream in(ReadTextFile(path));
  std::string line;
  while (std::getline(in, line)) {
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    std::istringstream values(line.substr(colon + 1));
    std::vector<double> numbers;
    std::string token;
    bool numeric = true;
    while (values >> token) {
      char* end = nullptr;
      const double v = std::strtod(token.c_str(), &end);
      if (end != token.c_str() + token.size()) {
        numeric = false;
        break;
      }
      numbers.push_back(v);
    }
    if (numeric && !numbers.empty()) out[line.substr(0, colon)] = std::move(numbers);
  }
  return out;
}

const std::vector<double>& CalibValue(const std::map<std::string, std::vector<double>>& calib, const std::string& key,
                                      size_t count, const fs::path& path) {
  auto it = calib.find(key);
  RAYFUSION_CHECK(it != calib.end(), path.string(), ": calibration key '", key, "' is missing");
  RAYFUSION_CHECK(it->second.size() == count, path.string(), ": calibration key '", key, "' needs ", count,
                  " numbers, found ", it->second.size());
  for (double v : it->second)
    RAYFUSION_CHECK(std::isfinite(v), path.string(), ": calibration key '", key, "' holds NaN or infinity");
  return it->second;
}

// [R | T] from a KITTI "R:" (9) and "T:" (3) pair.
Pose RigidFromCalib(const fs::path& path) {
  const auto calib = ReadCalibFile(path);
  const std::vector<double>& R = CalibValue(calib, "R", 9, path);
  const std::vector<double>& T = CalibValue(calib, "T", 3, path);
  return Pose::FromNumbers({R[0], R[1], R[2], T[0], R[3], R[4], R[5], T[1], R[6], R[7], R[8], T[2]}, path.string());
}

Pose Translation(double x, double y, double z) { return Pose(cv::Matx33d::eye(), cv::Vec3d(x, y, z)); }

bool LooksLikeDate(const std::string& s) {
  // yyyy_mm_dd
  if (s.size() < 10) return false;
  for (int i = 0; i < 10; ++i) {
    const bool want_sep = i == 4 || i == 7;
    if (want_sep ? s[i] != '_' : !std::isdigit(static_cast<unsigned char>(s[i]))) return false;
  }
  return true;
}

void CheckCamera(const std::string& camera) {
  RAYFUSION_CHECK(camera == "image_02" || camera == "image_03", "data.kitti.cameras: unknown camera '", camera,
                  "'; KITTI colour cameras are image_02 and image_03");
}

}  // namespace

KittiCalibration KittiCalibration::FromFolder(const fs::path& date_dir) {
  KittiCalibration c;
  const fs::path cam_path = date_dir / "calib_cam_to_cam.txt";
  const auto cam = ReadCalibFile(cam_path);
  c.P_rect_02 = CalibValue(cam, "P_rect_02", 12, cam_path);
  c.P_rect_03 = CalibValue(cam, "P_rect_03", 12, cam_path);
  const std::vector<double>& r = CalibValue(cam, "R_rect_00", 9, cam_path);
  c.R_rect_00 = cv::Matx33d(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8]);
  // R_rect_00 is a rotation: validate it the way poses are validated.
  Pose::FromNumbers({r[0], r[1], r[2], 0, r[3], r[4], r[5], 0, r[6], r[7], r[8], 0}, cam_path.string() + " (R_rect_00)");
  c.T_velo_to_cam = RigidFromCalib(date_dir / "calib_velo_to_cam.txt");
  c.T_imu_to_velo = RigidFromCalib(date_dir / "calib_imu_to_velo.txt");
  for (const char* cam_name : {"image_02", "image_03"}) c.K(cam_name);  // validates fx, fy > 0
  return c;
}

const std::vector<double>& KittiCalibration::P(const std::string& camera) const {
  CheckCamera(camera);
  return camera == "image_02" ? P_rect_02 : P_rect_03;
}

Intrinsics KittiCalibration::K(const std::string& camera) const {
  const std::vector<double>& p = P(camera);
  Intrinsics k;
  k.fx_px = p[0];
  k.cx_px = p[2];
  k.fy_px = p[5];
  k.cy_px = p[6];
  k.Validate(StrCat("calib_cam_to_cam.txt P_rect_0", camera.back()));
  return k;
}

double KittiCalibration::Baseline(const std::string& camera) const {
  const std::vector<double>& p = P(camera);
  return p[3] / p[0];
}

Pose KittiCalibration::CamFromImu(const std::string& camera) const {
  return Translation(Baseline(camera), 0, 0) * Pose(R_rect_00, cv::Vec3d(0, 0, 0)) * T_velo_to_cam * T_imu_to_velo;
}

Pose OxtsImuToWorld(const std::vector<double>& packet, double scale) {
  const double lat = packet[0], lon = packet[1], alt = packet[2];
  const double roll = packet[3], pitch = packet[4], yaw = packet[5];
  const cv::Vec3d t(scale * lon * M_PI * kEarthRadiusM / 180.0,
                    scale * kEarthRadiusM * std::log(std::tan((90.0 + lat) * M_PI / 360.0)), alt);
  const double cr = std::cos(roll), sr = std::sin(roll), cp = std::cos(pitch), sp = std::sin(pitch);
  const double cy = std::cos(yaw), sy = std::sin(yaw);
  const cv::Matx33d Rx(1, 0, 0, 0, cr, -sr, 0, sr, cr);
  const cv::Matx33d Ry(cp, 0, sp, 0, 1, 0, -sp, 0, cp);
  const cv::Matx33d Rz(cy, -sy, 0, sy, cy, 0, 0, 0, 1);
  return Pose(Rz * Ry * Rx, t);
}

namespace {

// Where a sequence's poses come from (see the header).
struct PoseSource {
  fs::path dir;                  // poses/<cam> or poses/; empty: OXTS
  bool from_cam2_poses = false;  // poses/ holds camera 2's poses
  std::string name;              // for the note: "poses/<cam>", "poses (image_02)", "oxts"
};

PoseSource FindPoseSource(const fs::path& drive_dir, const std::string& cam) {
  if (fs::is_directory(drive_dir / "poses" / cam)) return PoseSource{drive_dir / "poses" / cam, false, "poses/" + cam};
  if (fs::is_directory(drive_dir / "poses")) return PoseSource{drive_dir / "poses", true, "poses (image_02)"};
  return PoseSource{fs::path(), false, "oxts"};
}

// The raw date folder of `drive`: data.kitti.raw_root/<date> when set, else <root>/raw/<date>, else <root>/<date>.
fs::path DateFolder(const fs::path& root, const std::string& raw_root, const std::string& drive) {
  const std::string date = drive.substr(0, 10);
  if (!raw_root.empty()) {
    const fs::path date_dir = fs::path(raw_root) / date;
    RAYFUSION_CHECK(fs::is_directory(date_dir), date_dir.string(),
                    ": KITTI raw date folder does not exist (data.kitti.raw_root=", raw_root, ")");
    return date_dir;
  }
  if (fs::is_directory(root / "raw" / date)) return root / "raw" / date;
  if (fs::is_directory(root / date)) return root / date;
  Fail("KITTI raw date folder for drive ", drive, " not found: tried ", (root / "raw" / date).string(), " and ",
       (root / date).string(), "; set data.kitti.raw_root to the folder holding the date folders");
}

// One (drive, camera) sequence being listed.
struct KittiCamera {
  std::string cam;
  fs::path velodyne_dir, groundtruth_dir, color_dir, oxts_dir;  // groundtruth_dir empty: no GT
  PoseSource poses;
};

// Why frame `stem` cannot be used, or ""; reads its pose or OXTS numbers into *v.
std::string WhyFrameInvalid(const KittiCamera& c, const std::string& stem, std::vector<double>* v) {
  std::string why = WhyMissing(c.velodyne_dir / (stem + ".png"), "KITTI LiDAR depth (velodyne_raw)");
  if (why.empty() && !c.groundtruth_dir.empty()) why = WhyMissing(c.groundtruth_dir / (stem + ".png"), "KITTI ground truth");
  if (why.empty()) why = WhyMissing(c.color_dir / (stem + ".png"), "KITTI raw colour image");
  if (!why.empty()) return why;
  if (!c.poses.dir.empty()) {
    const fs::path p = c.poses.dir / (stem + ".txt");
    why = ReadFrameNumbers(p, "pose file", v);
    if (why.empty() && !Pose::IsValidMatrix(*v, 1e-3, &why)) why = StrCat(p.string(), ": invalid pose: ", why);
    return why;
  }
  const fs::path p = c.oxts_dir / (stem + ".txt");
  why = ReadFrameNumbers(p, "OXTS packet", v);
  if (!why.empty()) return why;
  if (v->size() != kOxtsValues) return StrCat(p.string(), ": an OXTS packet holds ", kOxtsValues, " values, found ", v->size());
  for (int k = 0; k < 6; ++k)
    if (!std::isfinite((*v)[k])) return StrCat(p.string(), ": OXTS position/orientation holds NaN or infinity");
  if (std::abs((*v)[0]) >= 90.0) return StrCat(p.string(), ": OXTS latitude ", (*v)[0], " is not in (-90, 90)");
  return std::string();
}

// The camera-to-world poses of the kept frames from their numbers (values[i] for candidate i): OXTS with
// scale and origin from the first kept frame, its camera anchored at the identity; or pose files, camera-2
// poses moved by the stereo baseline for image_03.
std::vector<Pose> KeptPoses(const KittiCamera& c, const KittiCalibration& calib, const std::vector<int64_t>& kept,
                            const std::vector<std::string>& stems, const std::vector<std::vector<double>>& values) {
  std::vector<Pose> poses;
  if (kept.empty()) return poses;
  if (c.poses.dir.empty()) {
    const std::vector<double>& first = values[kept.front()];
    const double scale = std::cos(first[0] * M_PI / 180.0);
    const Pose imu_from_cam = calib.CamFromImu(c.cam).Inverse();
    const cv::Vec3d origin = OxtsImuToWorld(first, scale).t();
    Pose world_from_first;
    for (size_t n = 0; n < kept.size(); ++n) {
      const Pose imu = OxtsImuToWorld(values[kept[n]], scale);
      const Pose world_from_cam = Pose(imu.R(), imu.t() - origin) * imu_from_cam;
      if (n == 0) world_from_first = world_from_cam.Inverse();
      poses.push_back(world_from_first * world_from_cam);
    }
    return poses;
  }
  const Pose cam2_from_cam = c.poses.from_cam2_poses && c.cam == "image_03"
                                 ? Translation(calib.Baseline("image_02") - calib.Baseline("image_03"), 0, 0)
                                 : Pose::Identity();
  for (int64_t i : kept)
    poses.push_back(Pose::FromNumbers(values[i], (c.poses.dir / (stems[i] + ".txt")).string()) * cam2_from_cam);
  return poses;
}

// Lists camera `cam` of the drive (depth completion folder `drive_dir`, raw folder `raw_drive`) into `index`.
void ListCamera(const fs::path& drive_dir, const fs::path& raw_drive, const KittiCalibration& calib,
                const std::string& cam, DatasetIndex* index) {
  KittiCamera c;
  c.cam = cam;
  c.velodyne_dir = drive_dir / "proj_depth" / "velodyne_raw" / cam;
  const fs::path gt_dir = drive_dir / "proj_depth" / "groundtruth" / cam;
  if (fs::is_directory(gt_dir)) c.groundtruth_dir = gt_dir;
  c.color_dir = raw_drive / cam / "data";
  c.oxts_dir = raw_drive / "oxts" / "data";
  IndexedSequence seq;
  seq.info.id = drive_dir.filename().string() + "/" + cam;
  seq.gt_units_per_metre = seq.sparse_units_per_metre = kKittiDepthUnitsPerMetre;
  const Intrinsics K = calib.K(cam);
  const std::vector<fs::path> velodyne = ListFiles(c.velodyne_dir, {".png"});
  RAYFUSION_CHECK(!velodyne.empty(), c.velodyne_dir.string(), ": no LiDAR pngs");
  // The frames are the depth-completion frames: every stem of velodyne_raw/ and groundtruth/ (the two
  // hold the same frames), so a frame missing one of them is skipped with a note instead of never
  // existing. The raw colour and OXTS folders hold more frames by design (DC drops 5 at each end).
  const std::vector<std::string> stems =
      UnionOfStems({velodyne, c.groundtruth_dir.empty() ? std::vector<fs::path>{} : ListFiles(c.groundtruth_dir, {".png"})});
  c.poses = FindPoseSource(drive_dir, cam);

  std::vector<std::vector<double>> values(stems.size());
  const FrameSelection sel = index->SelectFrames(static_cast<int64_t>(stems.size()), [&](int64_t i) {
    return WhyFrameInvalid(c, stems[static_cast<size_t>(i)], &values[static_cast<size_t>(i)]);
  });
  const std::vector<Pose> poses = KeptPoses(c, calib, sel.kept, stems, values);
  for (size_t n = 0; n < sel.kept.size(); ++n) {
    const std::string& stem = stems[static_cast<size_t>(sel.kept[n])];
    IndexedFrame f;
    f.id = stem;
    f.rgb = c.color_dir / (stem + ".png");
    f.sparse_depth = c.velodyne_dir / (stem + ".png");
    if (!c.groundtruth_dir.empty()) f.gt_depth = c.groundtruth_dir / (stem + ".png");
    f.K = K;
    f.cam_to_world = poses[n];
    seq.frames.push_back(std::move(f));
  }
  const std::string where = index->Where(seq.info.id);
  if (!index->AddSequence(std::move(seq), sel)) return;
  if (c.groundtruth_dir.empty())
    index->Note(StrCat(where, ": no ground truth (", gt_dir.string(), " does not exist): gt_depth_m is empty"));
  index->Note(StrCat(where, ": poses from ", c.poses.name));
}

}  // namespace

void KittiOptions::Bind(OptionBinder& b) {
  b.Str("data.kitti.raw_root", &raw_root,
        "KITTI raw root (date folders with colour, oxts, calibration); empty = <data.root>/raw, or <data.root> "
        "itself when it holds the date folders");
  b.Strs("data.kitti.cameras", &cameras, "KITTI cameras to read (image_02 = left colour, image_03 = right)");
}

DatasetIndex ListKitti(const Config& cfg, Split split) {
  DatasetIndex index("kitti", "sequence", ReaderOptions::FromConfig(cfg, split));
  const ReaderOptions& opt = index.options();
  const KittiOptions kitti = ReadOptions<KittiOptions>(cfg);
  const std::vector<std::string>& cameras = kitti.cameras;
  RAYFUSION_CHECK(!cameras.empty(), "data.kitti.cameras is empty: name image_02 and/or image_03");
  for (const std::string& c : cameras) CheckCamera(c);
  const std::string& raw_root = kitti.raw_root;

  index.Root("KITTI root");
  const fs::path split_dir = opt.root / opt.split_name;
  RAYFUSION_CHECK(fs::is_directory(split_dir), split_dir.string(), ": folder does not exist (", opt.split_key, "=",
                  opt.split_name, "; KITTI depth completion has train/ and val/)");
  const std::vector<fs::path> drives = ListDirectories(split_dir);
  RAYFUSION_CHECK(!drives.empty(), split_dir.string(), ": no drive folders");

  std::map<std::string, KittiCalibration> calib_cache;
  for (const fs::path& drive_dir : drives) {
    const std::string drive = drive_dir.filename().string();
    RAYFUSION_CHECK(LooksLikeDate(drive), drive_dir.string(), ": drive folder name does not start with its date (yyyy_mm_dd)");
    const fs::path date_dir = DateFolder(opt.root, raw_root, drive);
    auto calib = calib_cache.find(date_dir.string());
    if (calib == calib_cache.end()) calib = calib_cache.emplace(date_dir.string(), KittiCalibration::FromFolder(date_dir)).first;
    for (const std::string& cam : cameras) {
      if (index.Full()) break;
      ListCamera(drive_dir, date_dir / drive, calib->second, cam, &index);
    }
  }
  index.CheckNotEmpty(StrCat(split_dir.string(), ": no KITTI sequence with usable frames"));
  return index;
}

}  // namespace rayfusion
