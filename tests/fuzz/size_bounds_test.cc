// Bounded under bad sizes: inputs that are valid files but absurd in size either work within a stated memory
// bound or are refused with an error naming the file (or frame) before the memory is spent.
//   - a colour image far larger than the rest of its recording (8000 x 6000 in a recording of small frames),
//     in every reader's layout: refused on its header while the address space may grow by 64 MiB only (its
//     decoded pixels alone are 137 MiB); ScanNet, whose colour is resized to the depth by design, reads it
//     within 512 MiB;
//   - a frame of that size throughout (colour and depth): `rayfusion infer` refuses it before the model runs
//     (eval.max_frame_pixels), naming the frame;
//   - a sparse map with every pixel set: evaluates like any other, all of its samples used;
//   - a recording of 100,000 tiny frames: indexed within 512 MiB of address space (about 2.6 KB a frame, the
//     paths of its files; printed).
#include <gtest/gtest.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

#include <fstream>
#include <iostream>
#include <string>

#include "config/config_tree.h"
#include "core/error.h"
#include "data/sequence_dataset.h"
#include "eval/metrics_record.h"
#include "fuzz_datasets.h"
#include "fuzz_harness.h"
#include "support/cli_testing.h"
#include "support/testing.h"

namespace rayfusion::fuzz {
namespace {

// Writes a `width` x `height` colour image in the format of `path`'s extension (black: small on disk).
void WriteLargeColour(const fs::path& path, int width, int height) {
  const cv::Mat large(height, width, CV_8UC3, cv::Scalar(30, 60, 90));
  ASSERT_TRUE(cv::imwrite(path.string(), large)) << path;
}

std::unique_ptr<SequenceDataset> OpenDataset(const FuzzDataset& d, const fs::path& root) {
  std::vector<std::string> overrides = d.overrides;
  overrides.push_back("data.root=" + root.string());
  return BuildDataset(LoadConfig("", overrides), Split::kTrain);
}

void ReadAll(const SequenceDataset& dataset) {
  for (int64_t s = 0; s < dataset.NumSequences(); ++s)
    for (int64_t i = 0; i < dataset.Sequence(s).num_frames; ++i) dataset.LoadFrame(s, i);
}

// The first colour image the reader checks against its frame's depth (or, with `size_checked` false, the
// first it resizes).
const FileTarget* ColourTarget(const FuzzDataset& d, bool size_checked) {
  for (const FileTarget& t : d.targets)
    if (t.kind == FileKind::kColourImage && t.size_checked == size_checked) return &t;
  return nullptr;
}

TEST(SizeBounds, AColourImageFarLargerThanItsDepthIsRefusedOnItsHeaderInEveryLayout) {
  testing::TempDir dir;
  const std::vector<FuzzDataset> datasets = {MakeVoidDataset(dir / "void"), MakeKittiDataset(dir / "kitti"),
                                             MakeTumDataset(dir / "tum"), MakeSevenScenesDataset(dir / "7scenes"),
                                             MakeFolderDataset(dir / "folder", "matrix")};
  for (const FuzzDataset& d : datasets) {
    const FileTarget* colour = ColourTarget(d, true);
    ASSERT_NE(colour, nullptr) << d.name;
    const fs::path root = dir / ("case_" + std::to_string(&d - datasets.data()));
    ResetCopy(d.pristine, root);
    WriteLargeColour(root / colour->rel, 8000, 6000);
    // Indexing (which reads headers only: 7-Scenes refuses the image there) and reading, under the bound: an
    // error that comes after decoding the 137 MiB of pixels cannot happen within it.
    std::string message;
    {
      ScopedMemoryBound bound(uint64_t{64} << 20);
      message = testing::ErrorMessageOf([&] { ReadAll(*OpenDataset(d, root)); });
    }
    EXPECT_NE(message.find(colour->rel.filename().string()), std::string::npos) << d.name << ": " << message;
    EXPECT_NE(message.find("8000x6000"), std::string::npos) << d.name << ": " << message;
  }
}

TEST(SizeBounds, ScanNetResizesALargeColourImageToItsDepthWithinABound) {
  testing::TempDir dir;
  const FuzzDataset d = MakeScanNetDataset(dir / "scannet");
  const FileTarget* colour = ColourTarget(d, false);
  ASSERT_NE(colour, nullptr);
  const fs::path root = dir / "case";
  ResetCopy(d.pristine, root);
  WriteLargeColour(root / colour->rel, 8000, 6000);
  const std::unique_ptr<SequenceDataset> dataset = OpenDataset(d, root);
  ScopedMemoryBound bound(uint64_t{512} << 20);
  const Frame frame = dataset->LoadFrame(0, 0);
  EXPECT_EQ(frame.rgb.size(), frame.gt_depth_m.size());
}

TEST(SizeBounds, InferRefusesAFrameOverTheMaxFramePixelsBeforeRunningTheModel) {
  testing::TempDir dir;
  const testing::TinyRun run = testing::TrainTinyRun(dir / "tiny", 3);
  const std::vector<std::string> base = {"infer", "--checkpoint", run.checkpoint.string(), "data.name=folder",
                                         "data.root=" + run.recording.string(), "system.log_level=warn"};
  std::vector<std::string> args = base;
  args.insert(args.end(), {"--output", (dir / "ok").string()});
  ASSERT_EQ(testing::RunRayfusion(args).code, 0) << "the recording as it is runs";
  // 48x32 frames; a limit of 1,000 pixels refuses all of them, at the first.
  args = base;
  args.insert(args.end(), {"--output", (dir / "refused").string(), "eval.max_frame_pixels=1000"});
  const testing::CliResult r = testing::RunRayfusion(args);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("frame 0 is 48x32 (1536 pixels), more than eval.max_frame_pixels = 1000"), std::string::npos)
      << r.err;
  // Frames of 2400x1800 (4.3 M pixels) throughout: a recording the readers take, which the default limit
  // (2048 x 2048) refuses at its first frame.
  for (const char* stem : {"0", "1", "2"}) testing::ResizeFolderFrame(run.recording, stem, cv::Size(2400, 1800));
  args = base;
  args.insert(args.end(), {"--output", (dir / "large").string()});
  const testing::CliResult large = testing::RunRayfusion(args);
  EXPECT_EQ(large.code, 1);
  EXPECT_NE(large.err.find("frame 0 is 2400x1800 (4320000 pixels), more than eval.max_frame_pixels = 4194304"),
            std::string::npos)
      << large.err;
}

TEST(SizeBounds, ASparseMapWithEveryPixelSetEvaluatesWithAllItsSamples) {
  testing::TempDir dir;
  const testing::TinyRun run = testing::TrainTinyRun(dir / "tiny", 2);
  for (const fs::path& gt : {run.recording / "gt" / "0.png", run.recording / "gt" / "1.png"}) {
    cv::Mat depth_mm = cv::imread(gt.string(), cv::IMREAD_UNCHANGED);
    depth_mm.setTo(1500, depth_mm == 0);  // every pixel a sample, where the ground truth has holes too
    ASSERT_TRUE(cv::imwrite((run.recording / "sparse" / gt.filename()).string(), depth_mm));
  }
  const testing::CliResult r = testing::RunRayfusion(
      {"eval", "--checkpoint", run.checkpoint.string(), "--output", (dir / "eval").string(), "data.name=folder",
       "data.root=" + run.recording.string(), "data.eval_sparse.policy=dataset", "system.log_level=warn"});
  ASSERT_EQ(r.code, 0) << r.err;
  const std::vector<FrameResult> frames = ReadPerFrameCsv(dir / "eval" / "per_frame.csv");
  ASSERT_EQ(frames.size(), 2u);
  for (const FrameResult& f : frames) EXPECT_EQ(f.sparse_points, 48 * 32) << f.frame_id;
}

// Resident memory of this process (VmRSS, bytes).
uint64_t ResidentBytes() {
  std::ifstream in("/proc/self/status");
  for (std::string line; std::getline(in, line);)
    if (line.rfind("VmRSS:", 0) == 0) return std::stoull(line.substr(6)) * 1024;
  return 0;
}

TEST(SizeBounds, ARecordingOfAHundredThousandTinyFramesIsIndexedWithinABound) {
  constexpr int kFrames = 100000;
  testing::TempDir dir;
  const fs::path rec = dir / "rec";
  for (const char* folder : {"rgb", "sparse"}) fs::create_directories(rec / folder);
  constexpr int kLinksPerFile = 50000;  // ext4 allows 65,000 links to one inode
  std::string poses;
  for (int i = 0; i < kFrames; ++i) {
    const fs::path rgb = dir / StrCat("rgb_", i / kLinksPerFile, ".png");
    const fs::path sparse = dir / StrCat("sparse_", i / kLinksPerFile, ".png");
    if (i % kLinksPerFile == 0) {
      ASSERT_TRUE(cv::imwrite(rgb.string(), cv::Mat(4, 4, CV_8UC3, cv::Scalar(10, 20, 30))));
      ASSERT_TRUE(cv::imwrite(sparse.string(), cv::Mat(4, 4, CV_16U, cv::Scalar(1000))));
    }
    const std::string stem = std::to_string(i) + ".png";
    // Hard links: 200,000 files in a second or two, each a valid frame.
    ASSERT_EQ(::link(rgb.c_str(), (rec / "rgb" / stem).c_str()), 0) << stem;
    ASSERT_EQ(::link(sparse.c_str(), (rec / "sparse" / stem).c_str()), 0) << stem;
    poses += StrCat("1 0 0 ", 0.001 * i, " 0 1 0 0 0 0 1 0 0 0 0 1\n");
  }
  testing::WriteFile(rec / "poses.txt", poses);
  testing::WriteFile(rec / "K.txt", "4 0 2\n0 4 2\n0 0 1\n");
  const uint64_t before = ResidentBytes();
  std::unique_ptr<SequenceDataset> dataset;
  {
    ScopedMemoryBound bound(uint64_t{512} << 20);
    dataset = BuildDataset(LoadConfig("", {"data.name=folder", "data.root=" + rec.string()}), Split::kTrain);
    ASSERT_EQ(dataset->NumSequences(), 1);
    ASSERT_EQ(dataset->Sequence(0).num_frames, kFrames);
    const Frame last = dataset->LoadFrame(0, kFrames - 1);
    EXPECT_EQ(last.frame_id, std::to_string(kFrames - 1));
  }
  const uint64_t after = ResidentBytes();
  std::cout << "100,000 tiny frames indexed: resident memory grew by " << (after - before) / double(1 << 20)
            << " MiB (" << (after - before) / double(kFrames) << " bytes a frame)" << std::endl;
}

}  // namespace
}  // namespace rayfusion::fuzz
