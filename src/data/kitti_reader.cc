#include "data/kitti_reader.h"

#include <spdlog/spdlog.h>

#include <cctype>
#include <cmath>
#include <sstream>

#include "core/config.h"
#include "core/error.h"
#include "core/file_util.h"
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

KittiReader::KittiReader(const Config& cfg, Split split) {
  const ReaderOptions opt = ReaderOptions::FromConfig(cfg, split);
  const std::vector<std::string> cameras = cfg.GetStringList("data.kitti.cameras");
  RAYFUSION_CHECK(!cameras.empty(), "data.kitti.cameras is empty: name image_02 and/or image_03");
  for (const std::string& c : cameras) CheckCamera(c);
  const std::string raw_root = cfg.GetString("data.kitti.raw_root");

  RAYFUSION_CHECK(fs::is_directory(opt.root), opt.root.string(), ": KITTI root does not exist (data.root)");
  const fs::path split_dir = opt.root / opt.split_name;
  RAYFUSION_CHECK(fs::is_directory(split_dir), split_dir.string(), ": folder does not exist (", opt.split_key, "=",
                  opt.split_name, "; KITTI depth completion has train/ and val/)");
  const std::vector<fs::path> drives = ListDirectories(split_dir);
  RAYFUSION_CHECK(!drives.empty(), split_dir.string(), ": no drive folders");

  std::map<std::string, KittiCalibration> calib_cache;
  for (const fs::path& drive_dir : drives) {
    const std::string drive = drive_dir.filename().string();
    RAYFUSION_CHECK(LooksLikeDate(drive), drive_dir.string(), ": drive folder name does not start with its date (yyyy_mm_dd)");
    const std::string date = drive.substr(0, 10);
    fs::path date_dir;
    if (!raw_root.empty()) {
      date_dir = fs::path(raw_root) / date;
      RAYFUSION_CHECK(fs::is_directory(date_dir), date_dir.string(), ": KITTI raw date folder does not exist (data.kitti.raw_root=",
                      raw_root, ")");
    } else if (fs::is_directory(opt.root / "raw" / date)) {
      date_dir = opt.root / "raw" / date;
    } else if (fs::is_directory(opt.root / date)) {
      date_dir = opt.root / date;
    } else {
      Fail("KITTI raw date folder for drive ", drive, " not found: tried ", (opt.root / "raw" / date).string(), " and ",
           (opt.root / date).string(), "; set data.kitti.raw_root to the folder holding the date folders");
    }
    auto calib_it = calib_cache.find(date_dir.string());
    if (calib_it == calib_cache.end())
      calib_it = calib_cache.emplace(date_dir.string(), KittiCalibration::FromFolder(date_dir)).first;
    const KittiCalibration& calib = calib_it->second;
    const fs::path raw_drive = date_dir / drive;

    for (const std::string& cam : cameras) {
      if (opt.max_sequences > 0 && static_cast<int64_t>(sequences_.size()) >= opt.max_sequences) break;
      KittiSequence seq;
      seq.info.id = drive + "/" + cam;
      seq.velodyne_dir = drive_dir / "proj_depth" / "velodyne_raw" / cam;
      const fs::path gt_dir = drive_dir / "proj_depth" / "groundtruth" / cam;
      if (fs::is_directory(gt_dir)) seq.groundtruth_dir = gt_dir;
      seq.color_dir = raw_drive / cam / "data";
      seq.K = calib.K(cam);
      const std::vector<fs::path> velodyne = ListFiles(seq.velodyne_dir, {".png"});
      RAYFUSION_CHECK(!velodyne.empty(), seq.velodyne_dir.string(), ": no LiDAR pngs");
      // The frames are the depth-completion frames: every stem of velodyne_raw/ and groundtruth/ (the two
      // hold the same frames), so a frame missing one of them is skipped with a note instead of never
      // existing. The raw colour and OXTS folders hold more frames by design (DC drops 5 at each end).
      const std::vector<std::string> stems =
          UnionOfStems({velodyne, seq.groundtruth_dir.empty() ? std::vector<fs::path>{} : ListFiles(seq.groundtruth_dir, {".png"})});

      // Pose source (see the header).
      fs::path pose_dir;
      bool from_cam2_poses = false;
      if (fs::is_directory(drive_dir / "poses" / cam)) {
        pose_dir = drive_dir / "poses" / cam;
        seq.pose_source = "poses/" + cam;
      } else if (fs::is_directory(drive_dir / "poses")) {
        pose_dir = drive_dir / "poses";
        seq.pose_source = "poses (image_02)";
        from_cam2_poses = true;
      } else {
        seq.pose_source = "oxts";
      }

      std::vector<std::vector<double>> values(stems.size());
      const FrameSelection sel = SelectFrames(static_cast<int64_t>(stems.size()), opt, [&](int64_t i) {
        const std::string& stem = stems[static_cast<size_t>(i)];
        std::string why = WhyMissing(seq.velodyne_dir / (stem + ".png"), "KITTI LiDAR depth (velodyne_raw)");
        if (why.empty() && !seq.groundtruth_dir.empty())
          why = WhyMissing(seq.groundtruth_dir / (stem + ".png"), "KITTI ground truth");
        if (why.empty()) why = WhyMissing(seq.color_dir / (stem + ".png"), "KITTI raw colour image");
        if (!why.empty()) return why;
        std::vector<double>& v = values[static_cast<size_t>(i)];
        if (!pose_dir.empty()) {
          const fs::path p = pose_dir / (stem + ".txt");
          why = ReadFrameNumbers(p, "pose file", &v);
          if (why.empty() && !Pose::IsValidMatrix(v, 1e-3, &why)) why = StrCat(p.string(), ": invalid pose: ", why);
          return why;
        }
        const fs::path p = raw_drive / "oxts" / "data" / (stem + ".txt");
        why = ReadFrameNumbers(p, "OXTS packet", &v);
        if (!why.empty()) return why;
        if (v.size() != kOxtsValues) return StrCat(p.string(), ": an OXTS packet holds ", kOxtsValues, " values, found ", v.size());
        for (int k = 0; k < 6; ++k)
          if (!std::isfinite(v[k])) return StrCat(p.string(), ": OXTS position/orientation holds NaN or infinity");
        if (std::abs(v[0]) >= 90.0) return StrCat(p.string(), ": OXTS latitude ", v[0], " is not in (-90, 90)");
        return std::string();
      });

      if (!sel.kept.empty() && pose_dir.empty()) {
        // OXTS: scale and origin from the sequence's first frame, then anchor its camera at the identity.
        const std::vector<double>& first = values[sel.kept.front()];
        const double scale = std::cos(first[0] * M_PI / 180.0);
        const Pose imu_from_cam = calib.CamFromImu(cam).Inverse();
        const cv::Vec3d origin = OxtsImuToWorld(first, scale).t();
        Pose world_from_first;
        for (size_t n = 0; n < sel.kept.size(); ++n) {
          const int64_t i = sel.kept[n];
          const Pose imu = OxtsImuToWorld(values[i], scale);
          const Pose world_from_cam = Pose(imu.R(), imu.t() - origin) * imu_from_cam;
          if (n == 0) world_from_first = world_from_cam.Inverse();
          seq.frames.push_back(FrameEntry{stems[static_cast<size_t>(i)], world_from_first * world_from_cam});
        }
      } else {
        const Pose cam2_from_cam = from_cam2_poses && cam == "image_03"
                                       ? Translation(calib.Baseline("image_02") - calib.Baseline("image_03"), 0, 0)
                                       : Pose::Identity();
        for (int64_t i : sel.kept) {
          const std::string& stem = stems[static_cast<size_t>(i)];
          const fs::path p = pose_dir / (stem + ".txt");
          seq.frames.push_back(FrameEntry{stem, Pose::FromNumbers(values[i], p.string()) * cam2_from_cam});
        }
      }

      if (!ReportSequenceSelection("kitti", StrCat("sequence ", seq.info.id), sel, &notes_)) continue;
      if (seq.groundtruth_dir.empty())
        notes_.push_back(StrCat("sequence ", seq.info.id, ": no ground truth (", gt_dir.string(),
                                " does not exist): gt_depth_m is empty"));
      notes_.push_back(StrCat("sequence ", seq.info.id, ": poses from ", seq.pose_source));
      seq.info.num_frames = static_cast<int64_t>(seq.frames.size());
      sequences_.push_back(std::move(seq));
    }
  }
  RAYFUSION_CHECK(!sequences_.empty(), split_dir.string(), ": no KITTI sequence with usable frames",
                  WhatWasLeftOut(notes_));
}

const SequenceInfo& KittiReader::Sequence(int64_t sequence) const {
  return CheckedAt(sequences_, sequence, "kitti", "sequence").info;
}

Frame KittiReader::LoadFrame(int64_t sequence, int64_t frame) const {
  const KittiSequence& seq = CheckedAt(sequences_, sequence, "kitti", "sequence");
  const FrameEntry& e = CheckedAt(seq.frames, frame, "kitti", "frame", " in sequence " + seq.info.id);
  const fs::path color_path = seq.color_dir / (e.stem + ".png");
  const fs::path velodyne_path = seq.velodyne_dir / (e.stem + ".png");
  Frame f;
  f.sequence_id = seq.info.id;
  f.frame_id = e.stem;
  f.index = frame;
  f.rgb = ReadRgbImage(color_path);
  f.sparse_depth_m = ReadDepthMetres(velodyne_path, kKittiDepthUnitsPerMetre);
  CheckSameSize(f.rgb, color_path, f.sparse_depth_m, velodyne_path);
  if (!seq.groundtruth_dir.empty()) {
    const fs::path gt_path = seq.groundtruth_dir / (e.stem + ".png");
    f.gt_depth_m = ReadDepthMetres(gt_path, kKittiDepthUnitsPerMetre);
    CheckSameSize(f.rgb, color_path, f.gt_depth_m, gt_path);
  }
  f.K = seq.K;
  f.cam_to_world = e.cam_to_world;
  f.has_pose = true;
  return f;
}

}  // namespace rayfusion
