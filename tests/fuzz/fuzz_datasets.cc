#include "fuzz_datasets.h"

#include <opencv2/core.hpp>

#include <cstdio>

#include "core/error.h"
#include "data/synthetic_generator.h"
#include "support/pipeline_test_dataset.h"
#include "support/reader_test_util.h"
#include "support/rgbd_benchmark_test_util.h"

namespace rayfusion::fuzz {

namespace {

constexpr int kW = 24, kH = 16;

// Colour with texture (so png truncation cuts into the image data) and depth with a hole and a ramp.
cv::Mat Colour(int seed) {
  cv::Mat bgr(kH, kW, CV_8UC3);
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u)
      bgr.at<cv::Vec3b>(v, u) = cv::Vec3b(static_cast<uchar>(11 * u + seed), static_cast<uchar>(17 * v), static_cast<uchar>((u * v + 7 * seed) % 251));
  return bgr;
}

cv::Mat Depth16(double metres, double units_per_metre, int holes_every) {
  cv::Mat d(kH, kW, CV_16UC1);
  for (int v = 0; v < kH; ++v)
    for (int u = 0; u < kW; ++u)
      d.at<uint16_t>(v, u) = (u + v) % holes_every == 0 ? 0 : static_cast<uint16_t>((metres + 0.01 * u) * units_per_metre);
  return d;
}

cv::Mat Sparse16(double metres, double units_per_metre) {
  cv::Mat d = cv::Mat::zeros(kH, kW, CV_16UC1);
  for (int v = 1; v < kH; v += 5)
    for (int u = 2; u < kW; u += 6) d.at<uint16_t>(v, u) = static_cast<uint16_t>((metres + 0.02 * v) * units_per_metre);
  return d;
}

std::string KText() { return "20 0 11.5\n0 21 7.5\n0 0 1\n"; }

// A 4x4 matrix file (pose, ScanNet intrinsics): its first 12 numbers are a valid 3x4 one.
FileTarget FourByFour(const fs::path& rel) {
  FileTarget t{rel, FileKind::kNumbers};
  t.also_valid_counts = {12};
  return t;
}

// A dataset `name` whose valid files are under `dir`, opened with `overrides` (data.root aside); its
// targets are added as its files are written.
FuzzDataset Dataset(std::string name, const fs::path& dir, std::vector<std::string> overrides) {
  FuzzDataset d;
  d.name = std::move(name);
  d.pristine = dir;
  d.overrides = std::move(overrides);
  return d;
}

std::string Stem10(int i) {
  char s[16];
  std::snprintf(s, sizeof(s), "%010d", i);
  return s;
}

}  // namespace

FuzzDataset MakeScanNetDataset(const fs::path& dir) {
  FuzzDataset d = Dataset("scannet", dir, {"data.name=scannet", "data.train_split=scannetv2_train.txt"});
  GenerateSyntheticDataset(testing::TinySyntheticOptions(1, 0, 0, 2, kW, kH), dir);
  const fs::path scene = fs::path("scans") / SyntheticSceneId(Split::kTrain, 0);
  for (int i = 0; i < 2; ++i) {
    const std::string n = std::to_string(i);
    FileTarget colour{scene / "color" / (n + ".jpg"), FileKind::kColourImage};
    colour.size_checked = false;  // ScanNet colour is resized to the depth resolution by design
    d.targets.push_back(colour);
    d.targets.push_back({scene / "depth" / (n + ".png"), FileKind::kDepthImage});
    d.targets.push_back(FourByFour(scene / "pose" / (n + ".txt")));
  }
  d.targets.push_back(FourByFour(scene / "intrinsic" / "intrinsic_depth.txt"));
  FileTarget split{"scannetv2_train.txt", FileKind::kList};
  split.lines_name_files = false;  // scene folders
  d.targets.push_back(split);
  return d;
}

FuzzDataset MakeVoidDataset(const fs::path& dir) {
  FuzzDataset d = Dataset("void", dir, {"data.name=void", "data.void.density=150", "data.train_split=train"});
  const fs::path seq = fs::path("void_150") / "data" / "room";
  testing::WriteFile(dir / seq / "K.txt", KText());
  const char* const columns[] = {"image", "sparse_depth", "validity_map", "ground_truth", "absolute_pose", "intrinsics"};
  std::vector<std::string> lists(6);
  for (int i = 0; i < 2; ++i) {
    const std::string stem = StrCat("15520979", i, ".5257");
    const fs::path files[6] = {seq / "image" / (stem + ".png"),        seq / "sparse_depth" / (stem + ".png"),
                               seq / "validity_map" / (stem + ".png"), seq / "ground_truth" / (stem + ".png"),
                               seq / "absolute_pose" / (stem + ".txt"), seq / "K.txt"};
    testing::WriteImage(dir / files[0], Colour(i));
    testing::WriteImage(dir / files[1], Depth16(2.0 + i, 256.0, 1000));  // values everywhere; the map decides
    cv::Mat valid = cv::Mat::zeros(kH, kW, CV_16UC1);
    valid.at<uint16_t>(3, 4) = 256;
    valid.at<uint16_t>(9, 17) = 256;
    testing::WriteImage(dir / files[2], valid);
    testing::WriteImage(dir / files[3], Depth16(2.0 + i, 256.0, 7));
    testing::WritePoseFile(dir / files[4], testing::TestPose(0.02 * i, {0.0, 0.0, 0.05 * i}));
    for (int c = 0; c < 6; ++c) lists[c] += files[c].string() + "\n";
    d.targets.push_back({files[0], FileKind::kColourImage});
    d.targets.push_back({files[1], FileKind::kDepthImage});
    d.targets.push_back({files[2], FileKind::kMaskImage});
    d.targets.push_back({files[3], FileKind::kDepthImage});
    d.targets.push_back(FourByFour(files[4]));
  }
  d.targets.push_back({seq / "K.txt", FileKind::kNumbers});
  for (int c = 0; c < 6; ++c) {
    const fs::path list = fs::path("void_150") / StrCat("train_", columns[c], ".txt");
    testing::WriteFile(dir / list, lists[c]);
    d.targets.push_back({list, FileKind::kList});
  }
  return d;
}

FuzzDataset MakeKittiDataset(const fs::path& dir) {
  FuzzDataset d = Dataset("kitti", dir, {"data.name=kitti", "data.train_split=train", "data.kitti.cameras=[image_02]"});
  const std::string date = "2011_09_26", drive = "2011_09_26_drive_0001_sync";
  const fs::path calib = fs::path("raw") / date;
  // Only the keys the reader uses (plus the date line), so that every number of these files matters.
  testing::WriteFile(dir / calib / "calib_cam_to_cam.txt",
                     "calib_time: 09-Jan-2012 13:57:47\nR_rect_00: 1 0 0 0 1 0 0 0 1\n"
                     "P_rect_02: 100 0 11.5 6 0 100 7.5 0 0 0 1 0\nP_rect_03: 100 0 11.5 -47 0 100 7.5 0 0 0 1 0\n");
  testing::WriteFile(dir / calib / "calib_velo_to_cam.txt", "calib_time: 15-Mar-2012 11:37:16\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0.1 -0.2 -0.3\n");
  testing::WriteFile(dir / calib / "calib_imu_to_velo.txt", "calib_time: 25-May-2012 16:47:16\nR: 1 0 0 0 1 0 0 0 1\nT: -0.8 0.3 -0.9\n");
  for (const char* f : {"calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"})
    d.targets.push_back({calib / f, FileKind::kNumbers});
  for (int i = 5; i < 7; ++i) {
    const std::string stem = Stem10(i);
    const fs::path dc = fs::path("train") / drive / "proj_depth";
    const fs::path velodyne = dc / "velodyne_raw" / "image_02" / (stem + ".png");
    const fs::path gt = dc / "groundtruth" / "image_02" / (stem + ".png");
    const fs::path colour = calib / drive / "image_02" / "data" / (stem + ".png");
    const fs::path oxts = calib / drive / "oxts" / "data" / (stem + ".txt");
    testing::WriteImage(dir / velodyne, Sparse16(10.0 + i, 256.0));
    testing::WriteImage(dir / gt, Depth16(5.0 + i, 256.0, 5));
    testing::WriteImage(dir / colour, Colour(i));
    std::string line = StrCat("49.0 ", 8.4 + 1e-5 * i, " 110.5 0.01 -0.02 ", 0.3 + 0.01 * i);
    for (int k = 6; k < 30; ++k) line += StrCat(" ", 0.1 * k);
    testing::WriteFile(dir / oxts, line + "\n");
    d.targets.push_back({velodyne, FileKind::kDepthImage});
    d.targets.push_back({gt, FileKind::kDepthImage});
    d.targets.push_back({colour, FileKind::kColourImage});
    FileTarget packet{oxts, FileKind::kNumbers};
    packet.used_numbers = 6;  // lat lon alt roll pitch yaw; the other 24 (velocities, accuracies) are not read
    d.targets.push_back(packet);
  }
  return d;
}

FuzzDataset MakeFolderDataset(const fs::path& dir, const std::string& pose_format) {
  FuzzDataset d = Dataset("folder (" + pose_format + " poses)", dir,
                          {"data.name=folder", "data.folder.sparse_scale=1000", "data.folder.gt_scale=1000"});
  const bool all = pose_format == "matrix";
  testing::WriteFile(dir / "K.txt", KText());
  if (all) d.targets.push_back({"K.txt", FileKind::kNumbers});
  std::string poses;
  for (int i = 0; i < 2; ++i) {
    const std::string stem = StrCat("frame", i);
    const fs::path rgb = fs::path("rgb") / (stem + (i == 0 ? ".png" : ".jpg"));
    const fs::path sparse = fs::path("sparse") / (stem + ".png");
    const fs::path gt = fs::path("gt") / (stem + ".png");
    testing::WriteImage(dir / rgb, Colour(i));
    testing::WriteImage(dir / sparse, Sparse16(1.5 + i, 1000.0));
    testing::WriteImage(dir / gt, Depth16(1.5 + i, 1000.0, 9));
    if (all) {
      d.targets.push_back({rgb, FileKind::kColourImage});
      d.targets.push_back({sparse, FileKind::kDepthImage});
      d.targets.push_back({gt, FileKind::kDepthImage});
    }
    const Pose pose = testing::TestPose(0.05 * i, {0.1 * i, 0.0, 0.02 * i});
    if (pose_format == "tum") {
      // t x y z qx qy qz qw: a turn of 0.05 rad about y per frame.
      poses += StrCat(100.0 + 0.1 * i, " ", 0.1 * i, " 0 ", 0.02 * i, " 0 ", std::sin(0.025 * i), " 0 ", std::cos(0.025 * i), "\n");
    } else if (pose_format == "files") {
      testing::WritePoseFile(dir / "poses" / (stem + ".txt"), pose);
      d.targets.push_back(FourByFour(fs::path("poses") / (stem + ".txt")));
    } else {
      const cv::Matx44d M = pose.Matrix();
      for (int k = 0; k < 16; ++k) poses += StrCat(M.val[k], k == 15 ? "\n" : " ");
    }
  }
  if (pose_format != "files") {
    testing::WriteFile(dir / "poses.txt", poses);
    FileTarget target{"poses.txt", FileKind::kNumbers};
    if (pose_format == "matrix") target.also_valid_counts = {16 + 12};  // the second line a 3x4 pose
    d.targets.push_back(target);
  }
  return d;
}

FuzzDataset MakeTumDataset(const fs::path& dir) {
  // data.root is the sequence folder itself; the case's folder name holds no camera name, so say it.
  FuzzDataset d = Dataset("tum", dir, {"data.name=tum", "data.tum.camera=fr1"});
  const testing::TumTestRecording rec = testing::SimpleTumRecording(2, cv::Size(640, 480));
  rec.Write(dir);
  for (size_t i = 0; i < rec.depth_times.size(); ++i) {
    d.targets.push_back({fs::path("rgb") / (testing::TumStamp(rec.rgb_times[i]) + ".png"), FileKind::kColourImage});
    d.targets.push_back({fs::path("depth") / (testing::TumStamp(rec.depth_times[i]) + ".png"), FileKind::kDepthImage});
  }
  d.targets.push_back({"rgb.txt", FileKind::kTimestampList});
  d.targets.push_back({"depth.txt", FileKind::kTimestampList});
  FileTarget gt{"groundtruth.txt", FileKind::kTimestampList};
  gt.timestamp_pose_lines = true;
  d.targets.push_back(gt);
  return d;
}

FuzzDataset MakeSevenScenesDataset(const fs::path& dir) {
  FuzzDataset d = Dataset("sevenscenes", dir, {"data.name=sevenscenes"});
  testing::WriteSevenScenesSequence(dir / "chess", 1, 2);
  testing::WriteFile(dir / "chess" / "TrainSplit.txt", "sequence1\n");
  for (int i = 0; i < 2; ++i) {
    const fs::path frame = fs::path("chess") / "seq-01" / testing::SevenScenesFrameName(i);
    d.targets.push_back({frame.string() + ".color.png", FileKind::kColourImage});
    d.targets.push_back({frame.string() + ".depth.png", FileKind::kDepthImage});
    d.targets.push_back(FourByFour(frame.string() + ".pose.txt"));
  }
  FileTarget split{fs::path("chess") / "TrainSplit.txt", FileKind::kList};
  split.lines_name_files = false;  // "sequence1" names seq-01
  d.targets.push_back(split);
  return d;
}

}  // namespace rayfusion::fuzz
