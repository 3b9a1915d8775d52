// KITTI depth completion (Uhrig et al.) joined with KITTI raw colour, calibration and OXTS
// (../shared/docs/datasets.md):
//
//   <root>/<split>/<drive>/proj_depth/velodyne_raw/<cam>/<frame>.png   sparse LiDAR, metres x 256
//   <root>/<split>/<drive>/proj_depth/groundtruth/<cam>/<frame>.png    semi-dense GT (optional)
//   <raw>/<date>/<drive>/<cam>/data/<frame>.png                        colour
//   <raw>/<date>/<drive>/oxts/data/<frame>.txt                         GPS/IMU (30 values)
//   <raw>/<date>/calib_{cam_to_cam,velo_to_cam,imu_to_velo}.txt
//
// <split> is the value of data.<split>_split (a folder under <root>: "train" or "val"); <cam> ranges over
// data.kitti.cameras (image_02, image_03); <date> is the first 10 characters of the drive name. The raw root
// is data.kitti.raw_root when set; otherwise <root>/raw when <root>/raw/<date> exists (the layout of
// ../shared/data/kitti), else <root> itself when <root>/<date> exists. One sequence per (drive, camera),
// id "<drive>/<cam>". K = P_rect_02 / P_rect_03 (fx = P[0,0], fy = P[1,1], cx = P[0,2], cy = P[1,2]).
//
// Poses, in this order of preference:
//   1. <root>/<split>/<drive>/poses/<cam>/<frame>.txt: the user's own odometry, 4x4 (or 3x4)
//      camera-to-world of that camera, used as given;
//   2. <root>/<split>/<drive>/poses/<frame>.txt: the user's own camera-2 (image_02) poses; image_03 gets
//      them moved by the rectified stereo baseline from calib_cam_to_cam.txt;
//   3. OXTS, as pykitti computes them (Mercator with scale = cos(lat of the sequence's first frame),
//      R = Rz(yaw) Ry(pitch) Rx(roll), T_cam_imu = T_k R_rect_00 T_velo_to_cam T_imu_to_velo with T_k the
//      translation by P_rect_0k[0,3] / P_rect_0k[0,0] along x, T_w_cam = T_w_imu T_cam_imu^-1), re-anchored
//      so that the sequence's first frame is the identity.
// The frames are the stems of velodyne_raw/<cam> and groundtruth/<cam>. A frame missing its LiDAR, ground
// truth (when the folder exists), raw colour or pose / OXTS file, or whose pose or OXTS packet is unreadable,
// NaN or invalid, is skipped, warned about and listed in Notes() (data.bad_frame_policy=error makes it an
// error naming the file). Without a groundtruth folder gt_depth_m is empty and Notes() says so.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "data/indexed_dataset.h"

namespace rayfusion {

// The calibration of one KITTI raw date folder.
struct KittiCalibration {
  std::vector<double> P_rect_02, P_rect_03;  // 3x4 row-major
  cv::Matx33d R_rect_00;
  Pose T_velo_to_cam;  // unrectified camera 0 <- Velodyne
  Pose T_imu_to_velo;  // Velodyne <- IMU

  static KittiCalibration FromFolder(const std::filesystem::path& date_dir);
  // "image_02" or "image_03".
  const std::vector<double>& P(const std::string& camera) const;
  Intrinsics K(const std::string& camera) const;
  // Rectified camera <camera> from the IMU: T_k R_rect_00 T_velo_to_cam T_imu_to_velo.
  Pose CamFromImu(const std::string& camera) const;
  // Translation of camera <camera> in rectified camera 0 coordinates along x: P[0,3] / P[0,0] (metres).
  double Baseline(const std::string& camera) const;
};

// One OXTS packet's IMU-to-world pose (pykitti's pose_from_oxts_packet). `packet` holds the 30 values;
// `scale` = cos(lat_0 pi / 180) of the sequence's first frame.
Pose OxtsImuToWorld(const std::vector<double>& packet, double scale);

// data.kitti.* (core/option_binder.h).
struct KittiOptions {
  std::string raw_root;                                        // empty = <data.root>/raw or data.root
  std::vector<std::string> cameras = {"image_02", "image_03"};  // left and right colour
  void Bind(OptionBinder& b);
};

// One sequence per (drive, camera) of the split and their frames (reads the calibration, the pose or OXTS
// files and the folder listings; decodes no image).
DatasetIndex ListKitti(const Config& cfg, Split split);

using KittiReader = IndexedReader<&ListKitti, &LoadColourAndDepthPngs>;

}  // namespace rayfusion
