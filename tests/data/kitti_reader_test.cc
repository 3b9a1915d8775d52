#include "data/kitti_reader.h"

#include <gtest/gtest.h>

#include <cmath>

#include "core/config.h"
#include "data/clip_dataset.h"
#include "geometry/projection.h"
#include "support/reader_test_util.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::ExpectErrorContaining;
using testing::TempDir;

constexpr int kW = 24, kH = 10;
const std::string kDate = "2011_09_26";
const std::string kDrive = "2011_09_26_drive_0001_sync";
constexpr double kB2 = 0.06, kB3 = -0.47;  // rectified baselines, metres
constexpr double kLon0 = 8.4, kLonStep = 1e-5, kLat = 49.0;

std::string Stem(int i) {
  char s[16];
  std::snprintf(s, sizeof(s), "%010d", i);
  return s;
}

// Velodyne x forward, y left, z up -> camera x right, y down, z forward; IMU = Velodyne.
void WriteCalib(const fs::path& date_dir) {
  testing::WriteFile(date_dir / "calib_cam_to_cam.txt",
                     StrCat("calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n",
                            "R_rect_00: 1 0 0 0 1 0 0 0 1\n",
                            "P_rect_00: 100 0 11.5 0 0 100 4.5 0 0 0 1 0\n",
                            "P_rect_02: 100 0 11.5 ", 100 * kB2, " 0 100 4.5 0 0 0 1 0\n",
                            "P_rect_03: 100 0 11.5 ", 100 * kB3, " 0 100 4.5 0 0 0 1 0\n"));
  testing::WriteFile(date_dir / "calib_velo_to_cam.txt",
                     "calib_time: 15-Mar-2012 11:37:16\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\ndelta_f: 0 0\n");
  testing::WriteFile(date_dir / "calib_imu_to_velo.txt", "calib_time: 25-May-2012 16:47:16\nR: 1 0 0 0 1 0 0 0 1\nT: 0 0 0\n");
}

std::string OxtsLine(double lat, double lon, double alt, double roll, double pitch, double yaw) {
  std::string line = StrCat(lat, " ", lon, " ", alt, " ", roll, " ", pitch, " ", yaw);
  for (int k = 6; k < 30; ++k) line += " 0";
  return line + "\n";
}

// A depth-completion drive with frames [first, first + n) for both cameras, its raw colour and OXTS
// (driving east, so the camera moves along its +z) under `raw_dir`.
void WriteKitti(const fs::path& root, const fs::path& raw_dir, int first, int n, bool with_gt,
                const std::string& drive = kDrive) {
  WriteCalib(raw_dir / kDate);
  for (const char* cam : {"image_02", "image_03"}) {
    for (int i = first; i < first + n; ++i) {
      const fs::path dc = root / "train" / drive / "proj_depth";
      cv::Mat lidar(kH, kW, CV_16UC1, cv::Scalar(0));
      lidar.at<uint16_t>(3, 4) = static_cast<uint16_t>(256 * 10 + i);
      lidar.at<uint16_t>(8, 20) = 256 * 20;
      testing::WriteImage(dc / "velodyne_raw" / cam / (Stem(i) + ".png"), lidar);
      if (with_gt) testing::WriteImage(dc / "groundtruth" / cam / (Stem(i) + ".png"), cv::Mat(kH, kW, CV_16UC1, cv::Scalar(256 * 5)));
    }
  }
  for (int i = 0; i < first + n + 5; ++i) {  // raw drives hold the frames the DC folders skip
    for (const char* cam : {"image_02", "image_03"})
      testing::WriteImage(raw_dir / kDate / drive / cam / "data" / (Stem(i) + ".png"), cv::Mat(kH, kW, CV_8UC3, cv::Scalar(9, 8, 7)));
    testing::WriteFile(raw_dir / kDate / drive / "oxts" / "data" / (Stem(i) + ".txt"),
                       OxtsLine(kLat, kLon0 + kLonStep * i, 110, 0, 0, 0));
  }
}

Config TestConfig(const fs::path& root) { return testing::ReaderConfig("kitti", root); }

TEST(OxtsImuToWorld, FollowsPykitti) {
  std::vector<double> p(30, 0.0);
  p[2] = 5.0;            // alt
  p[5] = M_PI / 2;       // yaw
  Pose T = OxtsImuToWorld(p, 1.0);
  EXPECT_NEAR(cv::norm(T.t() - cv::Vec3d(0, 0, 5)), 0, 1e-9);
  EXPECT_NEAR(cv::norm(T.R() * cv::Vec3d(1, 0, 0) - cv::Vec3d(0, 1, 0)), 0, 1e-12) << "yaw about z";
  p[5] = 0;
  p[3] = 0.3;  // roll about x
  T = OxtsImuToWorld(p, 1.0);
  EXPECT_NEAR(cv::norm(T.R() * cv::Vec3d(0, 1, 0) - cv::Vec3d(0, std::cos(0.3), std::sin(0.3))), 0, 1e-12);
  p[3] = 0;
  p[0] = 10.0;  // lat
  p[1] = 2.0;   // lon
  const double scale = std::cos(10.0 * M_PI / 180);
  T = OxtsImuToWorld(p, scale);
  EXPECT_NEAR(T.t()[0], scale * 2.0 * M_PI * 6378137.0 / 180, 1e-6);
  EXPECT_NEAR(T.t()[1], scale * 6378137.0 * std::log(std::tan(100.0 * M_PI / 360)), 1e-6);
}

TEST(KittiReader, JoinsDepthCompletionWithRawAndOxts) {
  TempDir dir;
  WriteKitti(dir.path(), dir / "raw", 5, 4, /*with_gt=*/true);
  KittiReader reader(TestConfig(dir.path()), Split::kTrain);
  ASSERT_EQ(reader.NumSequences(), 2);
  EXPECT_EQ(reader.Sequence(0).id, kDrive + "/image_02");
  EXPECT_EQ(reader.Sequence(1).id, kDrive + "/image_03");
  ASSERT_EQ(reader.Sequence(0).num_frames, 4);
  const Frame f0 = reader.LoadFrame(0, 0);
  EXPECT_EQ(f0.frame_id, "0000000005");
  EXPECT_EQ(f0.rgb.size(), cv::Size(kW, kH));
  EXPECT_EQ(f0.rgb.at<cv::Vec3b>(0, 0), cv::Vec3b(7, 8, 9));
  EXPECT_EQ(cv::countNonZero(f0.sparse_depth_m), 2);
  EXPECT_NEAR(f0.sparse_depth_m.at<float>(3, 4), 10 + 5 / 256.0, 1e-6);
  EXPECT_NEAR(f0.gt_depth_m.at<float>(0, 0), 5.0, 1e-6);
  EXPECT_DOUBLE_EQ(f0.K.fx_px, 100);
  EXPECT_DOUBLE_EQ(f0.K.cx_px, 11.5);
  EXPECT_NEAR(f0.cam_to_world.TranslationNorm(), 0, 1e-9) << "re-anchored at the first frame";
  EXPECT_NEAR(f0.cam_to_world.RotationAngleRad(), 0, 1e-9);
  // Driving east with yaw 0: the IMU's x (forward) is the camera's z.
  const double step_m = std::cos(kLat * M_PI / 180) * 6378137.0 * kLonStep * M_PI / 180;
  const Frame f2 = reader.LoadFrame(1, 2);
  EXPECT_EQ(f2.frame_id, "0000000007");
  EXPECT_NEAR(cv::norm(f2.cam_to_world.t() - cv::Vec3d(0, 0, 2 * step_m)), 0, 1e-6);
  EXPECT_NEAR(f2.cam_to_world.RotationAngleRad(), 0, 1e-9);
  bool poses_noted = false;
  for (const auto& n : reader.Notes()) poses_noted |= n.find("poses from oxts") != std::string::npos;
  EXPECT_TRUE(poses_noted);
}

TEST(KittiReader, RawRootVariantsCamerasAndNoGroundTruth) {
  TempDir dir;
  WriteKitti(dir.path(), dir.path(), 0, 3, /*with_gt=*/false);  // date folders in <root> itself
  Config cfg = TestConfig(dir.path());
  cfg.Set("data.kitti.cameras", std::vector<std::string>{"image_03"});
  KittiReader reader(cfg, Split::kTrain);
  ASSERT_EQ(reader.NumSequences(), 1);
  EXPECT_EQ(reader.Sequence(0).id, kDrive + "/image_03");
  const Frame f = reader.LoadFrame(0, 1);
  EXPECT_TRUE(f.gt_depth_m.empty());
  EXPECT_DOUBLE_EQ(f.K.fx_px, 100);
  bool noted = false;
  for (const auto& n : reader.Notes()) noted |= n.find("no ground truth") != std::string::npos;
  EXPECT_TRUE(noted);

  // An explicit raw root elsewhere.
  TempDir other;
  fs::rename(dir / kDate, other / kDate);
  ExpectErrorContaining([&] { KittiReader r(cfg, Split::kTrain); }, {"raw", kDate, "data.kitti.raw_root"});
  cfg.Set("data.kitti.raw_root", other.path().string());
  EXPECT_EQ(KittiReader(cfg, Split::kTrain).Sequence(0).num_frames, 3);
  cfg.Set("data.kitti.cameras", std::vector<std::string>{"image_01"});
  ExpectErrorContaining([&] { KittiReader r(cfg, Split::kTrain); }, {"data.kitti.cameras", "image_01"});
}

TEST(KittiReader, UserPoseFiles) {
  TempDir dir;
  WriteKitti(dir.path(), dir / "raw", 0, 2, false);
  const fs::path drive = dir / "train" / kDrive;
  for (int i = 0; i < 2; ++i)
    testing::WritePoseFile(drive / "poses" / (Stem(i) + ".txt"), Pose(cv::Matx33d::eye(), cv::Vec3d(0, 0, 1.5 * i)));
  {
    KittiReader reader(TestConfig(dir.path()), Split::kTrain);
    // image_02: as given (not re-anchored); image_03: moved by the rectified baseline.
    EXPECT_NEAR(cv::norm(reader.LoadFrame(0, 1).cam_to_world.t() - cv::Vec3d(0, 0, 1.5)), 0, 1e-9);
    EXPECT_NEAR(cv::norm(reader.LoadFrame(1, 1).cam_to_world.t() - cv::Vec3d(kB2 - kB3, 0, 1.5)), 0, 1e-9);
  }
  // Per-camera files win over the camera-2 ones.
  for (int i = 0; i < 2; ++i)
    testing::WritePoseFile(drive / "poses" / "image_03" / (Stem(i) + ".txt"), Pose(cv::Matx33d::eye(), cv::Vec3d(7, 0, i)));
  KittiReader reader(TestConfig(dir.path()), Split::kTrain);
  EXPECT_NEAR(cv::norm(reader.LoadFrame(1, 1).cam_to_world.t() - cv::Vec3d(7, 0, 1)), 0, 1e-9);
  testing::WriteFile(drive / "poses" / (Stem(1) + ".txt"), "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 3\n");
  const KittiReader skipped(TestConfig(dir.path()), Split::kTrain);
  EXPECT_EQ(skipped.Sequence(0).num_frames, 1);
}

TEST(KittiReader, BadInputNamesTheFile) {
  TempDir dir;
  ExpectErrorContaining([&] { KittiReader r(TestConfig(dir.path()), Split::kTrain); }, {"train", "does not exist"});
  WriteKitti(dir.path(), dir / "raw", 0, 4, false);
  const Config cfg = TestConfig(dir.path());
  const fs::path raw_drive = dir / "raw" / kDate / kDrive;
  testing::WriteFile(raw_drive / "oxts/data" / (Stem(1) + ".txt"), OxtsLine(NAN, kLon0, 110, 0, 0, 0));
  testing::WriteImage(raw_drive / "image_02/data" / (Stem(2) + ".png"), cv::Mat(kH + 1, kW, CV_8UC3, cv::Scalar(1, 1, 1)));
  testing::WriteFile(raw_drive / "image_02/data" / (Stem(3) + ".png"), "garbage");
  KittiReader reader(cfg, Split::kTrain);
  ASSERT_EQ(reader.Sequence(0).num_frames, 3);  // the NaN packet's frame is skipped
  ExpectErrorContaining([&] { reader.LoadFrame(0, 1); }, {Stem(2) + ".png", "same size"});
  ExpectErrorContaining([&] { reader.LoadFrame(0, 2); }, {"image_02/data/" + Stem(3) + ".png"});
  Config strict = cfg;
  strict.Set("data.bad_frame_policy", std::string("error"));
  ExpectErrorContaining([&] { KittiReader r(strict, Split::kTrain); }, {"oxts/data/" + Stem(1) + ".txt", "NaN"});

  // A short OXTS packet or a missing one skips the frame with a note (an error with bad_frame_policy=error).
  testing::WriteFile(raw_drive / "oxts/data" / (Stem(1) + ".txt"), "49.0 8.4 110\n");
  EXPECT_TRUE(testing::HasNoteContaining(KittiReader(cfg, Split::kTrain).Notes(), {"skipped 1 frame", Stem(1) + ".txt", "30 values"}));
  ExpectErrorContaining([&] { KittiReader r(strict, Split::kTrain); }, {Stem(1) + ".txt", "30 values"});
  fs::remove(raw_drive / "oxts/data" / (Stem(1) + ".txt"));
  EXPECT_TRUE(testing::HasNoteContaining(KittiReader(cfg, Split::kTrain).Notes(), {"skipped 1 frame", Stem(1) + ".txt", "does not exist"}));
  ExpectErrorContaining([&] { KittiReader r(strict, Split::kTrain); }, {Stem(1) + ".txt", "does not exist"});
  fs::remove(raw_drive / "image_03/data" / (Stem(0) + ".png"));
  testing::WriteFile(dir / "raw" / kDate / "calib_cam_to_cam.txt", "R_rect_00: 1 0 0 0 1 0 0 0 1\nP_rect_02: 1 2 3\n");
  ExpectErrorContaining([&] { KittiReader r(cfg, Split::kTrain); }, {"calib_cam_to_cam.txt", "P_rect_02", "12 numbers"});
}

// A frame whose LiDAR, ground truth, raw colour, OXTS or pose file is missing is skipped with a note naming
// the file; LiDAR and ground truth both enumerate the frames, so either one missing is noticed.
TEST(KittiReader, FrameMissingAFileIsSkippedWithANoteNamingIt) {
  const std::string drive_dc = "train/" + kDrive + "/";
  const std::string drive_raw = "raw/" + kDate + "/" + kDrive + "/";
  for (const std::string missing :
       {drive_dc + "proj_depth/velodyne_raw/image_02/" + Stem(7) + ".png", drive_dc + "proj_depth/groundtruth/image_02/" + Stem(7) + ".png",
        drive_raw + "image_02/data/" + Stem(7) + ".png", drive_raw + "oxts/data/" + Stem(7) + ".txt",
        drive_dc + "poses/" + Stem(7) + ".txt"}) {
    SCOPED_TRACE(missing);
    TempDir dir;
    WriteKitti(dir.path(), dir / "raw", 5, 4, /*with_gt=*/true);
    if (missing.find("poses/") != std::string::npos)
      for (int i = 5; i < 9; ++i)
        testing::WritePoseFile(dir / drive_dc / "poses" / (Stem(i) + ".txt"), Pose(cv::Matx33d::eye(), cv::Vec3d(0, 0, i)));
    ASSERT_TRUE(fs::remove(dir / missing));
    Config cfg = TestConfig(dir.path());
    KittiReader reader(cfg, Split::kTrain);
    ASSERT_EQ(reader.Sequence(0).num_frames, 3);
    EXPECT_EQ(reader.LoadFrame(0, 2).frame_id, Stem(8));
    EXPECT_TRUE(testing::HasNoteContaining(reader.Notes(), {kDrive + "/image_02: skipped 1 frame: ", missing, "does not exist"}))
        << testing::Join(reader.Notes());
    cfg.Set("data.bad_frame_policy", std::string("error"));
    ExpectErrorContaining([&] { KittiReader r(cfg, Split::kTrain); }, {missing, "does not exist", "bad_frame_policy"});
  }
}

TEST(KittiReader, ADriveWithoutGroundTruthIsMarkedAndTrainingSkipsItWithANoteNamingIt) {
  TempDir dir;
  const std::string lidar_only = "2011_09_26_drive_0002_sync";
  WriteKitti(dir.path(), dir.path(), 0, 3, /*with_gt=*/true);
  WriteKitti(dir.path(), dir.path(), 0, 3, /*with_gt=*/false, lidar_only);
  const KittiReader reader(TestConfig(dir.path()), Split::kTrain);
  ASSERT_EQ(reader.NumSequences(), 4);
  int64_t with_gt = 0;
  for (int64_t s = 0; s < reader.NumSequences(); ++s) {
    const bool lidar = reader.Sequence(s).id.rfind(lidar_only, 0) == 0;
    EXPECT_EQ(reader.Sequence(s).has_ground_truth, !lidar) << reader.Sequence(s).id;
    with_gt += reader.Sequence(s).has_ground_truth;
  }
  EXPECT_EQ(with_gt, 2);
  // Training clips come from the drives with ground truth only; the others are named in a note and stay
  // readable (inference).
  SparseSamplerOptions dataset_points;
  dataset_points.policy = SparsePolicy::kDataset;
  ClipOptions o;
  o.length = 2;
  o.hflip = false;
  o.color_jitter = 0;
  const ClipDataset clips(reader, SparseSampler(dataset_points), o);
  EXPECT_EQ(clips.NumClips(), 4) << "2 clips of 2 frames in each of the 2 cameras with ground truth";
  for (int64_t c = 0; c < clips.NumClips(); ++c)
    for (const Frame& f : clips.LoadClip(c, 1)) ASSERT_FALSE(f.gt_depth_m.empty()) << f.sequence_id;
  ASSERT_EQ(clips.notes().size(), 1u);
  for (const char* part : {"2 of 4", "no ground truth", "2011_09_26_drive_0002_sync/image_02", "drive_0002_sync/image_03"})
    EXPECT_NE(clips.notes()[0].find(part), std::string::npos) << clips.notes()[0] << " lacks " << part;
  EXPECT_TRUE(reader.LoadFrame(2, 0).gt_depth_m.empty());

  // A training split with no ground truth at all is refused with what to do.
  TempDir bare;
  WriteKitti(bare.path(), bare.path(), 0, 3, /*with_gt=*/false, lidar_only);
  const KittiReader only_lidar(TestConfig(bare.path()), Split::kTrain);
  ExpectErrorContaining([&] { ClipDataset c(only_lidar, SparseSampler(dataset_points), o); },
                        {"no training sequence has ground truth", lidar_only, "data.train_split"});
}

TEST(KittiReader, RealSampleWithGroundTruthHasBothCamerasAndTheBenchmarksDensities) {
  RAYFUSION_REQUIRE_SHARED_DATA();
  Config cfg = TestConfig(testing::SharedDataDir() / "kitti_gt");
  cfg.Set("data.train_frames", std::vector<int64_t>{31, 41});  // stems 36-45: the held-out street
  const KittiReader reader(cfg, Split::kTrain);
  ASSERT_EQ(reader.NumSequences(), 2);
  for (int64_t s = 0; s < 2; ++s) {
    SCOPED_TRACE(reader.Sequence(s).id);
    EXPECT_TRUE(reader.Sequence(s).has_ground_truth);
    ASSERT_EQ(reader.Sequence(s).num_frames, 10);
    const Frame f = reader.LoadFrame(s, 0);
    EXPECT_EQ(f.frame_id, "0000000036");
    const double gt = cv::countNonZero(f.gt_depth_m > 0) / double(f.gt_depth_m.total());
    const double lidar = cv::countNonZero(f.sparse_depth_m > 0) / double(f.sparse_depth_m.total());
    EXPECT_GT(gt, 0.15);  // about 25 %
    EXPECT_LT(gt, 0.40);
    EXPECT_GT(lidar, 0.02);  // about 4 %
    EXPECT_LT(lidar, 0.08);
  }
  // The LiDAR-only drive of ../shared/data/kitti is marked as such.
  const KittiReader lidar_only(TestConfig(testing::SharedDataDir() / "kitti"), Split::kTrain);
  EXPECT_FALSE(lidar_only.Sequence(0).has_ground_truth);
}

TEST(KittiReader, RealSampleLidarReprojectsWithOxtsPoses) {
  RAYFUSION_REQUIRE_SHARED_DATA();
  const Config cfg = TestConfig(testing::SharedDataDir() / "kitti");
  KittiReader reader(cfg, Split::kTrain);
  ASSERT_EQ(reader.NumSequences(), 2);
  for (int64_t s = 0; s < 2; ++s) {
    SCOPED_TRACE(reader.Sequence(s).id);
    ASSERT_EQ(reader.Sequence(s).num_frames, 7);
    const Frame a = reader.LoadFrame(s, 2);
    const Frame b = reader.LoadFrame(s, 3);
    EXPECT_EQ(a.rgb.size(), cv::Size(1242, 375));
    EXPECT_TRUE(a.gt_depth_m.empty());
    const double density = cv::countNonZero(a.sparse_depth_m > 0) / double(a.sparse_depth_m.total());
    EXPECT_GT(density, 0.02);
    EXPECT_LT(density, 0.08);
    EXPECT_NEAR(a.K.fx_px, 721.5377, 1e-3);
    const ReprojectionStats st = ReprojectDepth(a.sparse_depth_m, a.K, a.cam_to_world, b.sparse_depth_m, b.K, b.cam_to_world, 1);
    EXPECT_GT(st.num_compared, 1000);
    EXPECT_LT(st.median_relative_error, 0.02);  // measured 0.65 % (image_02), 0.69 % (image_03)
    // Without the poses (identity) the check is worse, though not by much over one frame: on a flat road
    // driving straight ahead leaves the depth seen at each pixel nearly unchanged.
    const ReprojectionStats still = ReprojectDepth(a.sparse_depth_m, a.K, Pose(), b.sparse_depth_m, b.K, Pose(), 1);
    EXPECT_GT(still.median_relative_error, st.median_relative_error);
    std::printf("%s: LiDAR t->t+1 median relative error %.4f with OXTS poses, %.4f without (%lld compared), moved %.3f m\n",
                reader.Sequence(s).id.c_str(), st.median_relative_error, still.median_relative_error,
                static_cast<long long>(st.num_compared), RelativePose(a.cam_to_world, b.cam_to_world).TranslationNorm());
    // Over six frames the motion dominates: right poses stay accurate, the inverse convention does not.
    const Frame c = reader.LoadFrame(s, 0), d = reader.LoadFrame(s, 6);
    const ReprojectionStats far = ReprojectDepth(c.sparse_depth_m, c.K, c.cam_to_world, d.sparse_depth_m, d.K, d.cam_to_world, 1);
    const ReprojectionStats inverse =
        ReprojectDepth(c.sparse_depth_m, c.K, c.cam_to_world.Inverse(), d.sparse_depth_m, d.K, d.cam_to_world.Inverse(), 1);
    const ReprojectionStats far_still = ReprojectDepth(c.sparse_depth_m, c.K, Pose(), d.sparse_depth_m, d.K, Pose(), 1);
    std::printf("%s: LiDAR t->t+6 median relative error %.4f with OXTS poses, %.4f inverse, %.4f without, moved %.3f m\n",
                reader.Sequence(s).id.c_str(), far.median_relative_error, inverse.median_relative_error,
                far_still.median_relative_error, RelativePose(c.cam_to_world, d.cam_to_world).TranslationNorm());
    EXPECT_GT(far.num_compared, 500);
    EXPECT_LT(far.median_relative_error, 0.05);  // measured 2.8 % / 3.1 % over 5.6 m
    EXPECT_GT(inverse.median_relative_error, 3 * far.median_relative_error);  // measured 13 %
    EXPECT_NEAR(RelativePose(c.cam_to_world, d.cam_to_world).TranslationNorm(), 5.6, 0.5);
  }
}

}  // namespace
}  // namespace rayfusion
