#include "data/indexed_dataset.h"

#include <gtest/gtest.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include <memory>
#include <sstream>

#include "core/config.h"
#include "data/folder_reader.h"
#include "data/scannet_reader.h"
#include "support/reader_test_util.h"

namespace rayfusion {
namespace {

namespace fs = std::filesystem;
using testing::ExpectErrorContaining;
using testing::TempDir;

// Routes spdlog's default logger into a string for the object's lifetime.
class CapturedLog {
 public:
  CapturedLog() : previous_(spdlog::default_logger()) {
    auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(out_);
    sink->set_pattern("%v");
    auto logger = std::make_shared<spdlog::logger>("captured", sink);
    logger->set_level(spdlog::level::trace);
    spdlog::set_default_logger(logger);
  }
  ~CapturedLog() { spdlog::set_default_logger(previous_); }

  // How many logged lines contain `text`.
  int Count(const std::string& text) const {
    std::istringstream in(out_.str());
    int n = 0;
    for (std::string line; std::getline(in, line);) n += line.find(text) != std::string::npos;
    return n;
  }

 private:
  std::ostringstream out_;
  std::shared_ptr<spdlog::logger> previous_;
};

ReaderOptions Options() {
  ReaderOptions o;
  o.root = "/nowhere";
  return o;
}

// A sequence whose frames are the kept candidates of `selection`, frame ids "c<candidate>".
IndexedSequence SequenceOf(const std::string& id, const FrameSelection& selection) {
  IndexedSequence seq;
  seq.info.id = id;
  for (int64_t i : selection.kept) {
    IndexedFrame f;
    f.id = StrCat("c", i);
    f.K.fx_px = f.K.fy_px = 10.0 + static_cast<double>(i);
    f.cam_to_world = Pose(cv::Matx33d::eye(), cv::Vec3d(static_cast<double>(i), 0, 0));
    f.has_pose = i % 2 == 0;
    seq.frames.push_back(f);
  }
  return seq;
}

FrameSelection AllOf(const DatasetIndex& index, int64_t n) {
  return index.SelectFrames(n, [](int64_t) { return std::string(); });
}

// A loader that decodes nothing: a 4x3 colour image whose value is the frame id's length.
void LoadBlank(const IndexedSequence&, const IndexedFrame& frame, Frame* f) {
  f->rgb = cv::Mat(3, 4, CV_8UC3, cv::Scalar::all(static_cast<double>(frame.id.size())));
}

TEST(IndexedSequenceDataset, BoundsCheckNamesTheDatasetTheSequenceAndTheRange) {
  DatasetIndex index("demo", "scene", Options());
  index.AddSequence(SequenceOf("s", AllOf(index, 2)), AllOf(index, 2));
  index.Note("a note");
  const IndexedSequenceDataset data(std::move(index), &LoadBlank);
  EXPECT_EQ(data.Name(), "demo");
  ASSERT_EQ(data.NumSequences(), 1);
  EXPECT_EQ(data.Sequence(0).num_frames, 2);
  EXPECT_EQ(data.Notes(), (std::vector<std::string>{"a note"}));
  ExpectErrorContaining([&] { data.LoadFrame(0, 2); }, {"demo: frame 2 out of range [0, 2) in scene s"});
  ExpectErrorContaining([&] { data.LoadFrame(0, -1); }, {"demo: frame -1 out of range [0, 2) in scene s"});
  ExpectErrorContaining([&] { data.LoadFrame(1, 0); }, {"demo: sequence 1 out of range [0, 1)"});
  ExpectErrorContaining([&] { data.Sequence(-1); }, {"demo: sequence -1 out of range [0, 1)"});

  // The frame's ids, K and pose come from the index; a loader without sparse input gets zeros of the rgb's size.
  const Frame f = data.LoadFrame(0, 1);
  EXPECT_EQ(f.sequence_id, "s");
  EXPECT_EQ(f.frame_id, "c1");
  EXPECT_EQ(f.index, 1);
  EXPECT_DOUBLE_EQ(f.K.fx_px, 11.0);
  EXPECT_DOUBLE_EQ(f.cam_to_world.t()[0], 1.0);
  EXPECT_FALSE(f.has_pose);
  EXPECT_EQ(f.rgb.at<cv::Vec3b>(0, 0)[0], 2);
  ASSERT_EQ(f.sparse_depth_m.size(), f.rgb.size());
  EXPECT_EQ(f.sparse_depth_m.type(), CV_32F);
  EXPECT_EQ(cv::countNonZero(f.sparse_depth_m), 0);
  EXPECT_TRUE(f.gt_depth_m.empty());
}

TEST(DatasetIndex, SkipAndNoteIsRecordedOnceAndLogged) {
  CapturedLog log;
  DatasetIndex index("demo", "scene", Options());
  // 7 of 10 candidates skipped: SelectFrames warns about the first 5 one by one, so the note (recorded
  // once) is logged once too, naming the dataset, for the 2 that were not warned about.
  const FrameSelection sel = index.SelectFrames(10, [](int64_t i) { return i < 7 ? StrCat("f", i, " missing") : std::string(); });
  int checked = 0;
  EXPECT_TRUE(index.AddSequence(SequenceOf("s", sel), sel, [&](IndexedSequence& s) {
    ++checked;
    s.depth_size = cv::Size(4, 3);
  }));
  const std::string skipped = "scene s: skipped 7 frames: f0 missing; f1 missing; f2 missing; and 4 more";
  EXPECT_EQ(index.notes(), (std::vector<std::string>{skipped}));
  EXPECT_EQ(log.Count("demo: " + skipped), 1);
  EXPECT_EQ(log.Count("skipping frame: "), FrameSelection::kMaxWarnedSkips);
  EXPECT_EQ(checked, 1);
  ASSERT_EQ(index.NumSequences(), 1);
  EXPECT_EQ(index.SequenceAt(0).info.num_frames, 3);
  EXPECT_EQ(index.SequenceAt(0).depth_size, cv::Size(4, 3));

  // Few skips: noted, not logged again (each was warned about); a sequence left without frames is dropped,
  // its check not run, warned about and noted once.
  const FrameSelection none = index.SelectFrames(2, [](int64_t i) { return StrCat("g", i, " bad"); });
  EXPECT_FALSE(index.AddSequence(SequenceOf("t", none), none, [&](IndexedSequence&) { ++checked; }));
  EXPECT_EQ(checked, 1);
  EXPECT_EQ(index.NumSequences(), 1);
  EXPECT_EQ(index.notes(), (std::vector<std::string>{skipped, "scene t: skipped 2 frames: g0 bad; g1 bad",
                                                      "scene t: no usable frame, dropped"}));
  EXPECT_EQ(log.Count("demo: scene t: skipped"), 0);
  EXPECT_EQ(log.Count("demo: scene t: no usable frame, dropped"), 1);

  // Warn logs and records; Note only records.
  index.Warn("replaced something");
  index.Note("decided something");
  EXPECT_EQ(index.notes().back(), "decided something");
  EXPECT_EQ(index.notes()[index.notes().size() - 2], "replaced something");
  EXPECT_EQ(log.Count("demo: replaced something"), 1);
  EXPECT_EQ(log.Count("decided something"), 0);

  // A listing that adds other frames than it selected is a bug, caught here.
  ExpectErrorContaining([&] { index.AddSequence(SequenceOf("u", sel), AllOf(index, 4)); },
                        {"demo", "scene u", "lists 3 frames but 4 were selected"});
}

TEST(DatasetIndex, CapsAndTheEmptyIndexErrorSayWhatWasLeftOut) {
  ReaderOptions opt = Options();
  opt.max_sequences = 2;
  DatasetIndex index("demo", "recording", opt);
  EXPECT_EQ(index.SequencesToList(5), 2u);
  EXPECT_EQ(index.SequencesToList(1), 1u);
  const FrameSelection none = index.SelectFrames(1, [](int64_t) { return std::string("/data/r/rgb/0.png: colour image does not exist"); });
  index.AddSequence(SequenceOf("r", none), none);
  EXPECT_FALSE(index.Full());
  ExpectErrorContaining([&] { index.CheckNotEmpty("/data: no recording with usable frames"); },
                        {"/data: no recording with usable frames (recording r: skipped 1 frame: /data/r/rgb/0.png",
                         "recording r: no usable frame, dropped"});
  for (const char* id : {"a", "b"}) index.AddSequence(SequenceOf(id, AllOf(index, 1)), AllOf(index, 1));
  EXPECT_TRUE(index.Full());
  index.CheckNotEmpty("not thrown");
  EXPECT_EQ(DatasetIndex("demo", "scene", Options()).SequencesToList(5), 5u) << "max_sequences 0: all";
}

TEST(ReaderListing, FolderIndexIsBuiltWithoutDecodingAnImage) {
  TempDir dir;
  testing::WriteFile(dir / "K.txt", "14 0 7.5\n0 15 5.5\n0 0 1\n");
  for (const char* stem : {"f10", "f2", "f1"}) {
    testing::WriteFile(dir / "rgb" / StrCat(stem, ".png"), "not an image");
    testing::WriteFile(dir / "sparse" / StrCat(stem, ".png"), "not a png either");
  }
  const Config cfg = testing::ReaderConfig("folder", dir.path());
  const DatasetIndex index = ListFolder(cfg, Split::kTrain);
  ASSERT_EQ(index.NumSequences(), 1);
  const IndexedSequence& seq = index.SequenceAt(0);
  ASSERT_EQ(seq.info.num_frames, 3);
  const std::vector<std::string> ids = {"f1", "f2", "f10"};
  for (size_t i = 0; i < ids.size(); ++i) {
    const IndexedFrame& f = seq.frames[i];
    EXPECT_EQ(f.id, ids[i]);
    EXPECT_EQ(f.rgb, dir / "rgb" / (ids[i] + ".png"));
    EXPECT_EQ(f.sparse_depth, dir / "sparse" / (ids[i] + ".png"));
    EXPECT_TRUE(f.gt_depth.empty());
    EXPECT_FALSE(f.has_pose);
    EXPECT_DOUBLE_EQ(f.K.fx_px, 14.0);
  }
  // Decoding happens when a frame is loaded, and a bad file is an error naming it there: the sparse map's
  // header first (the colour image must have its size, checked before the colour is decoded), then the colour.
  const FolderReader reader(cfg, Split::kTrain);
  ExpectErrorContaining([&] { reader.LoadFrame(0, 1); }, {(dir / "sparse" / "f2.png").string(), "not a png"});
  ASSERT_TRUE(cv::imwrite((dir / "sparse" / "f2.png").string(), cv::Mat(11, 15, CV_16U, cv::Scalar(1000))));
  ExpectErrorContaining([&] { reader.LoadFrame(0, 1); }, {(dir / "rgb" / "f2.png").string(), "colour image"});
}

TEST(ReaderListing, ScanNetIndexReadsOnlyAPngHeader) {
  TempDir dir;
  const fs::path scene = dir / "scans" / "s";
  testing::WriteFile(scene / "intrinsic" / "intrinsic_depth.txt", "5 0 3.5 0\n0 5 2.5 0\n0 0 1 0\n0 0 0 1\n");
  for (int i = 0; i < 2; ++i) {
    testing::WriteImage(scene / "depth" / StrCat(i, ".png"), cv::Mat(6, 8, CV_16UC1, cv::Scalar(1000)));
    testing::TruncateFile(scene / "depth" / StrCat(i, ".png"), 0.6);  // the header survives, the pixels do not
    testing::WriteFile(scene / "color" / StrCat(i, ".jpg"), "not a jpeg");
    testing::WritePoseFile(scene / "pose" / StrCat(i, ".txt"), testing::TestPose(0.1 * i, cv::Vec3d(i, 0, 0)));
  }
  const Config cfg = testing::ReaderConfig("scannet", dir.path());
  const DatasetIndex index = ListScanNet(cfg, Split::kTrain);
  ASSERT_EQ(index.NumSequences(), 1);
  const IndexedSequence& seq = index.SequenceAt(0);
  EXPECT_EQ(seq.info.num_frames, 2);
  EXPECT_EQ(seq.depth_size, cv::Size(8, 6));
  EXPECT_EQ(seq.frames[1].gt_depth, scene / "depth" / "1.png");
  EXPECT_EQ(seq.frames[1].rgb, scene / "color" / "1.jpg");
  EXPECT_DOUBLE_EQ(seq.frames[1].cam_to_world.t()[0], 1.0);
  // Decoding happens when a frame is loaded: the truncated depth is an error naming it there.
  const ScanNetReader reader(cfg, Split::kTrain);
  ExpectErrorContaining([&] { reader.LoadFrame(0, 0); }, {(scene / "depth" / "0.png").string(), "truncated"});
}

}  // namespace
}  // namespace rayfusion
