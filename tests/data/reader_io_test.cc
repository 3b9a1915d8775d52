#include "data/reader_io.h"

#include <gtest/gtest.h>

#include <algorithm>

#include "config/config_tree.h"
#include "core/config.h"
#include "data/indexed_dataset.h"
#include "support/reader_test_util.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::ExpectErrorContaining;
using testing::TempDir;

TEST(NaturalLess, SortsNumbersByValue) {
  std::vector<std::string> names = {"10.png", "2.png", "0.png", "1.png", "frame10", "frame9", "01.png"};
  std::sort(names.begin(), names.end(), NaturalLess);
  EXPECT_EQ(names, (std::vector<std::string>{"0.png", "1.png", "01.png", "2.png", "10.png", "frame9", "frame10"}));
  EXPECT_FALSE(NaturalLess("a", "a"));
  EXPECT_TRUE(NaturalLess("a", "ab"));
}

TEST(ReadDepthImage, OpenCvAndPilStyle16BitPngsReadTheSame) {
  TempDir dir;
  cv::Mat values(5, 7, CV_16UC1);
  for (int v = 0; v < values.rows; ++v)
    for (int u = 0; u < values.cols; ++u) values.at<uint16_t>(v, u) = static_cast<uint16_t>(v * 10000 + u * 257 + 1);
  values.at<uint16_t>(0, 0) = 0;
  values.at<uint16_t>(4, 6) = 65535;
  testing::WriteImage(dir / "opencv.png", values);
  testing::WritePilStylePng16(dir / "pil.png", values);
  for (const char* name : {"opencv.png", "pil.png"}) {
    const cv::Mat read = ReadDepthImage(dir / name);
    ASSERT_EQ(read.type(), CV_16UC1) << name;
    EXPECT_EQ(cv::countNonZero(read != values), 0) << name << ": 16-bit values must round-trip (big-endian samples)";
  }
  const cv::Mat metres = ReadDepthMetres(dir / "pil.png", 256.0);
  EXPECT_FLOAT_EQ(metres.at<float>(4, 6), 65535.0f / 256.0f);
  EXPECT_EQ(metres.at<float>(0, 0), 0.0f);
  EXPECT_EQ(ReadPngSize(dir / "pil.png"), cv::Size(7, 5));
  EXPECT_EQ(ReadPngSize(dir / "opencv.png"), cv::Size(7, 5));
}

TEST(ReadDepthMetres, AcceptsThirtyTwoBitFloatDepth) {
  // 32-bit single-channel depth (VOID mentions it) cannot be a png; tiff carries it.
  TempDir dir;
  cv::Mat depth(3, 4, CV_32FC1, cv::Scalar(512.0f));
  depth.at<float>(1, 1) = 0.0f;
  testing::WriteImage(dir / "d32.tiff", depth);
  const cv::Mat m = ReadDepthMetres(dir / "d32.tiff", 256.0);
  ASSERT_EQ(m.type(), CV_32FC1);
  EXPECT_FLOAT_EQ(m.at<float>(0, 0), 2.0f);
  EXPECT_EQ(m.at<float>(1, 1), 0.0f);
  depth.at<float>(2, 3) = -1.0f;
  testing::WriteImage(dir / "negative.tiff", depth);
  ExpectErrorContaining([&] { ReadDepthMetres(dir / "negative.tiff", 256.0); }, {"negative.tiff", "pixel (3, 2)"});
}

TEST(ReadDepthImage, RejectsEightBitAndColourDepth) {
  TempDir dir;
  testing::WriteImage(dir / "d8.png", cv::Mat(4, 4, CV_8UC1, cv::Scalar(3)));
  testing::WriteImage(dir / "d3.png", cv::Mat(4, 4, CV_16UC3, cv::Scalar(3, 3, 3)));
  ExpectErrorContaining([&] { ReadDepthImage(dir / "d8.png"); }, {"d8.png", "8-bit"});
  ExpectErrorContaining([&] { ReadDepthImage(dir / "d3.png"); }, {"d3.png", "3 channels"});
}

TEST(ReadImages, MissingGarbageAndTruncatedFilesNameTheFile) {
  TempDir dir;
  ExpectErrorContaining([&] { ReadRgbImage(dir / "missing.png"); }, {"missing.png", "does not exist"});
  testing::WriteFile(dir / "garbage.png", "this is not a png at all, just bytes");
  ExpectErrorContaining([&] { ReadRgbImage(dir / "garbage.png"); }, {"garbage.png", "cannot decode"});
  ExpectErrorContaining([&] { ReadDepthImage(dir / "garbage.png"); }, {"garbage.png"});
  testing::WriteFile(dir / "empty.png", "");
  ExpectErrorContaining([&] { ReadDepthImage(dir / "empty.png"); }, {"empty.png", "empty"});

  cv::Mat colour(40, 60, CV_8UC3);
  cv::randu(colour, 0, 255);  // noise does not compress: truncation cuts into the image data
  testing::WriteImage(dir / "cut.png", colour);
  testing::WriteImage(dir / "cut.jpg", colour);
  testing::WriteImage(dir / "depth_cut.png", cv::Mat(40, 60, CV_16UC1, cv::Scalar(1234)));
  testing::TruncateFile(dir / "cut.png", 0.5);
  testing::TruncateFile(dir / "cut.jpg", 0.5);
  testing::TruncateFile(dir / "depth_cut.png", 0.7);
  ExpectErrorContaining([&] { ReadRgbImage(dir / "cut.png"); }, {"cut.png", "truncated"});
  ExpectErrorContaining([&] { ReadRgbImage(dir / "cut.jpg"); }, {"cut.jpg", "truncated"});
  ExpectErrorContaining([&] { ReadDepthImage(dir / "depth_cut.png"); }, {"depth_cut.png", "truncated"});

  // A png with a corrupt body but an intact end: the decoder itself must refuse it.
  testing::WriteImage(dir / "flipped.png", colour);
  std::string bytes = testing::ReadAllBytes(dir / "flipped.png");
  for (size_t i = 60; i < bytes.size() - 20; i += 7) bytes[i] = static_cast<char>(bytes[i] ^ 0x5A);
  testing::WriteFile(dir / "flipped.png", bytes);
  ExpectErrorContaining([&] { ReadRgbImage(dir / "flipped.png"); }, {"flipped.png"});
}

TEST(ReadImages, AbsurdSizesInTheHeaderAreRefusedBeforeDecoding) {
  TempDir dir;
  testing::WriteImage(dir / "ok.png", cv::Mat(4, 6, CV_16UC1, cv::Scalar(700)));
  const std::string png = testing::ReadAllBytes(dir / "ok.png");
  // 100000 x 100000 is beyond OpenCV's own limit too; 20000 x 20000 is not (OpenCV would allocate 800 MB).
  for (uint32_t side : {100000u, 20000u}) {
    const fs::path path = dir / StrCat("claims_", side, ".png");
    testing::WriteFile(path, testing::WithPngSize(png, side, side));
    const std::string size = StrCat(side, " x ", side);
    ExpectErrorContaining([&] { ReadDepthImage(path); }, {path.string(), size, "refused before decoding"});
    ExpectErrorContaining([&] { ReadRgbImage(path); }, {path.string(), size, "refused before decoding"});
    ExpectErrorContaining([&] { ReadPngSize(path); }, {path.string(), size});
  }
  testing::WriteFile(dir / "zero.png", testing::WithPngSize(png, 0, 4));
  ExpectErrorContaining([&] { ReadDepthImage(dir / "zero.png"); }, {"zero.png", "0 x 4"});
  // A jpeg's frame header (SOF0) claiming 60000 x 50000.
  testing::WriteImage(dir / "ok.jpg", cv::Mat(8, 8, CV_8UC3, cv::Scalar(1, 2, 3)));
  std::string jpg = testing::ReadAllBytes(dir / "ok.jpg");
  const size_t sof = jpg.find("\xFF\xC0");
  ASSERT_NE(sof, std::string::npos);
  jpg[sof + 5] = static_cast<char>(50000 >> 8);
  jpg[sof + 6] = static_cast<char>(50000 & 0xFF);
  jpg[sof + 7] = static_cast<char>(60000 >> 8);
  jpg[sof + 8] = static_cast<char>(60000 & 0xFF);
  testing::WriteFile(dir / "claims.jpg", jpg);
  ExpectErrorContaining([&] { ReadRgbImage(dir / "claims.jpg"); }, {"claims.jpg", "60000 x 50000", "refused before decoding"});
  // Sizes within the limit still read.
  EXPECT_EQ(ReadDepthImage(dir / "ok.png").size(), cv::Size(6, 4));
  EXPECT_EQ(ReadRgbImage(dir / "ok.jpg").size(), cv::Size(8, 8));
}

TEST(ReadRgbImage, ReturnsRgbOrder) {
  TempDir dir;
  testing::WriteImage(dir / "red.png", cv::Mat(3, 3, CV_8UC3, cv::Scalar(0, 0, 255)));  // BGR on disk
  const cv::Mat rgb = ReadRgbImage(dir / "red.png");
  ASSERT_EQ(rgb.type(), CV_8UC3);
  EXPECT_EQ(rgb.at<cv::Vec3b>(1, 1), cv::Vec3b(255, 0, 0));
}

TEST(ReadValidityMask, AcceptsVoidEncoding) {
  TempDir dir;
  cv::Mat v(2, 3, CV_16UC1, cv::Scalar(0));
  v.at<uint16_t>(1, 2) = 256;
  testing::WriteImage(dir / "valid.png", v);
  const cv::Mat mask = ReadValidityMask(dir / "valid.png");
  EXPECT_EQ(cv::countNonZero(mask), 1);
  EXPECT_EQ(mask.at<uint8_t>(1, 2), 255);
}

TEST(SelectFrames, StepSkipAndCap) {
  Config cfg = DefaultConfig();
  cfg.Set("data.frame_step", int64_t{2});
  cfg.Set("data.max_frames_per_sequence", int64_t{3});
  ReaderOptions opt = ReaderOptions::FromConfig(cfg, Split::kTrain);
  std::vector<int64_t> checked;
  const FrameSelection sel = SelectFrames(20, opt, [&](int64_t i) {
    checked.push_back(i);
    return i == 2 ? std::string("frame 2 is bad") : std::string();
  });
  EXPECT_EQ(sel.kept, (std::vector<int64_t>{0, 4, 6}));
  EXPECT_EQ(sel.num_skipped, 1);
  EXPECT_EQ(sel.skip_reasons, (std::vector<std::string>{"frame 2 is bad"}));
  EXPECT_EQ(SkippedFramesNote("scene s", sel), "scene s: skipped 1 frame: frame 2 is bad");
  EXPECT_EQ(checked, (std::vector<int64_t>{0, 2, 4, 6})) << "frames past the cap must not be read";

  cfg.Set("data.bad_frame_policy", std::string("error"));
  opt = ReaderOptions::FromConfig(cfg, Split::kTrain);
  ExpectErrorContaining([&] { SelectFrames(20, opt, [](int64_t i) { return i == 2 ? std::string("frame 2 is bad") : std::string(); }); },
                        {"frame 2 is bad", "bad_frame_policy"});
}

TEST(SelectFrames, NoteListsAFewReasonsAndCountsTheRest) {
  const ReaderOptions opt = ReaderOptions::FromConfig(DefaultConfig(), Split::kTrain);
  const FrameSelection sel = SelectFrames(10, opt, [](int64_t i) { return i < 6 ? StrCat("f", i, " missing") : std::string(); });
  EXPECT_EQ(sel.kept.size(), 4u);
  EXPECT_EQ(sel.num_skipped, 6);
  EXPECT_EQ(SkippedFramesNote("scene s", sel), "scene s: skipped 6 frames: f0 missing; f1 missing; f2 missing; and 3 more");
  // The index records the note when the sequence is added (data/indexed_dataset.h).
  DatasetIndex index("test", "scene", opt);
  auto sequence_of = [](const std::string& id, const FrameSelection& selection) {
    IndexedSequence seq;
    seq.info.id = id;
    seq.frames.resize(selection.kept.size());
    return seq;
  };
  index.AddSequence(sequence_of("s", sel), sel);
  EXPECT_EQ(index.notes(), (std::vector<std::string>{SkippedFramesNote("scene s", sel)}));
  const FrameSelection all = SelectFrames(3, opt, [](int64_t) { return std::string(); });
  index.AddSequence(sequence_of("t", all), all);
  EXPECT_EQ(index.notes().size(), 1u) << "no note when nothing was skipped";
}

TEST(ReaderIo, UnionOfStemsAndPerFrameFileReasons) {
  TempDir dir;
  EXPECT_EQ(UnionOfStems({{"d/10.png", "d/2.png"}, {"c/2.jpg", "c/3.jpg"}, {}}),
            (std::vector<std::string>{"2", "3", "10"}));
  EXPECT_EQ(WhyMissing(dir / "absent.png", "depth image"), (dir / "absent.png").string() + ": depth image does not exist");
  fs::create_directories(dir / "folder.png");
  EXPECT_NE(WhyMissing(dir / "folder.png", "depth image").find("is not a file"), std::string::npos);
  testing::WriteFile(dir / "pose.txt", "1 0 0 0\n0 1 0 0\n0 0 1 2\n0 0 0 1\n");
  Pose pose;
  EXPECT_EQ(ReadFramePose(dir / "pose.txt", &pose), "");
  EXPECT_DOUBLE_EQ(pose.t()[2], 2.0);
  testing::WriteFile(dir / "pose.txt", "1 0 zero 0\n");
  EXPECT_NE(ReadFramePose(dir / "pose.txt", &pose).find("'zero' is not a number"), std::string::npos);
  testing::WriteFile(dir / "pose.txt", "nan 0 0 0 0 1 0 0 0 0 1 0\n");
  EXPECT_NE(ReadFramePose(dir / "pose.txt", &pose).find("invalid pose"), std::string::npos);
  EXPECT_NE(ReadFramePose(dir / "none.txt", &pose).find("pose file does not exist"), std::string::npos);
}

TEST(SelectFrames, PerSplitFrameRangeHoldsOutTheRestOfARecording) {
  Config cfg = DefaultConfig();
  cfg.Set("data.train_frames", std::vector<int64_t>{0, 6});
  cfg.Set("data.test_frames", std::vector<int64_t>{6, 0});
  cfg.Set("data.frame_step", int64_t{2});
  auto all_valid = [](int64_t) { return std::string(); };
  EXPECT_EQ(SelectFrames(10, ReaderOptions::FromConfig(cfg, Split::kTrain), all_valid).kept,
            (std::vector<int64_t>{0, 2, 4}));
  EXPECT_EQ(SelectFrames(10, ReaderOptions::FromConfig(cfg, Split::kTest), all_valid).kept,
            (std::vector<int64_t>{6, 8}));
  EXPECT_EQ(SelectFrames(10, ReaderOptions::FromConfig(cfg, Split::kVal), all_valid).kept.size(), 5u);
  // A range past the recording's end gives no frames rather than reading outside it.
  cfg.Set("data.test_frames", std::vector<int64_t>{20, 30});
  EXPECT_TRUE(SelectFrames(10, ReaderOptions::FromConfig(cfg, Split::kTest), all_valid).kept.empty());
  cfg.Set("data.test_frames", std::vector<int64_t>{5, 3});
  ExpectErrorContaining([&] { ReaderOptions::FromConfig(cfg, Split::kTest); }, {"data.test_frames", "[5, 3]"});
  cfg.Set("data.test_frames", std::vector<int64_t>{5});
  ExpectErrorContaining([&] { ReaderOptions::FromConfig(cfg, Split::kTest); }, {"data.test_frames", "1 values"});
}

}  // namespace
}  // namespace rayfusion
