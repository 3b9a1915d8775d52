// The readers under fuzzing: every file of a small valid dataset of each layout (ScanNet, VOID, KITTI, TUM
// RGB-D, 7-Scenes, folder with matrix, TUM and per-frame poses) mutated in every way that fits it, each case read in full
// in-process, and a sample of them by `rayfusion data` in a child process (memory-bounded, with a timeout).
// Each case must end in an error naming the file or in the frame skipped with a warning naming it.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <iostream>
#include <map>
#include <set>

#include "core/config.h"
#include "core/error.h"
#include "data/sequence_dataset.h"
#include "fuzz_datasets.h"
#include "fuzz_harness.h"
#include "support/testing.h"
#include "config/config_tree.h"

namespace rayfusion::fuzz {
namespace {

constexpr uint64_t kInProcessMemoryBound = uint64_t{2} << 30;  // address space a case may add

std::vector<std::string> Overrides(const FuzzDataset& d, const fs::path& root) {
  std::vector<std::string> o = d.overrides;
  o.push_back("data.root=" + root.string());
  return o;
}

// What a full read returned: every frame by "sequence/frame", and the reader's notes.
struct ReadResult {
  std::set<std::string> frames;
  std::vector<std::string> notes;
};

// Indexes the dataset and reads every frame.
ReadResult ReadEverything(const Config& cfg) {
  const std::unique_ptr<SequenceDataset> dataset = BuildDataset(cfg, Split::kTrain);
  ReadResult read;
  for (int64_t s = 0; s < dataset->NumSequences(); ++s)
    for (int64_t i = 0; i < dataset->Sequence(s).num_frames; ++i) {
      const Frame frame = dataset->LoadFrame(s, i);
      read.frames.insert(frame.sequence_id + "/" + frame.frame_id);
    }
  read.notes = dataset->Notes();
  return read;
}

// A skip is a skip only if a frame of the pristine dataset is really missing from what the reader returned:
// a warning naming the file while every frame still comes back is a failure (the bad file was used).
Result CheckSkipDropsAFrame(Result r, const std::set<std::string>& pristine, const std::set<std::string>& read) {
  if (r.outcome != Outcome::kSkip) return r;
  for (const std::string& f : pristine)
    if (!read.count(f)) return r;
  return {Outcome::kFailure, "warned about the file but returned every frame of the pristine dataset (" +
                                 std::to_string(read.size()) + "): " + r.detail};
}

// Up to `count` case indices spread over the outcomes (round-robin over errors, skips and valid reads, evenly
// spaced within each), so that the child processes see every kind of ending.
std::vector<size_t> SampleForChildren(const std::vector<Outcome>& outcomes, size_t count) {
  std::map<Outcome, std::vector<size_t>> by_outcome;
  for (size_t i = 0; i < outcomes.size(); ++i) by_outcome[outcomes[i]].push_back(i);
  std::map<Outcome, size_t> take;
  for (size_t picked = 0, round = 0; picked < count && round < outcomes.size(); ++round)
    for (auto& [o, members] : by_outcome)
      if (picked < count && take[o] < members.size()) ++take[o], ++picked;
  std::vector<size_t> sample;
  for (auto& [o, members] : by_outcome)
    for (size_t j = 0; j < take[o]; ++j) sample.push_back(members[(2 * j + 1) * members.size() / (2 * take[o])]);
  std::sort(sample.begin(), sample.end());
  return sample;
}

// Every case of `d` read in-process (and a sample by the binary), with `extra` overrides on top of the
// dataset's (e.g. data.resize, which wraps every reader alike).
void FuzzReaderWith(const FuzzDataset& d, const std::vector<std::string>& extra, uint64_t seed,
                    size_t child_samples, int64_t min_cases) {
  const auto start = std::chrono::steady_clock::now();
  std::string what = d.name;
  for (const std::string& e : extra) what += " " + e;
  testing::TempDir work;
  const fs::path root = work / "case";
  std::vector<std::string> overrides = Overrides(d, root);
  overrides.insert(overrides.end(), extra.begin(), extra.end());
  const Config cfg = LoadConfig("", overrides);

  // The unmutated dataset reads without a word about any of its files: the mutations cause what follows.
  ResetCopy(d.pristine, root);
  std::set<std::string> pristine_frames;
  {
    Case none;
    none.name = "pristine";
    none.may_stay_valid = true;
    const Result r = RunInProcess(none, root, [&] {
      ReadResult read = ReadEverything(cfg);
      pristine_frames = read.frames;
      return read.notes;
    });
    ASSERT_EQ(r.outcome, Outcome::kValid) << what << ": the pristine dataset does not read cleanly: " << r.detail;
    ASSERT_FALSE(pristine_frames.empty()) << what << ": the pristine dataset has no frames";
  }

  const std::vector<Case> cases = MakeCases(d.targets, d.pristine, seed);
  Tally tally;
  std::vector<Outcome> outcomes;
  {
    ScopedMemoryBound bound(kInProcessMemoryBound);
    for (const Case& c : cases) {
      ResetCopy(d.pristine, root);
      const std::string not_made = testing::ErrorMessageOf([&] { c.apply(root); });
      std::set<std::string> frames;
      const Result r =
          not_made.empty()
              ? CheckSkipDropsAFrame(RunInProcess(c, root, [&] {
                                       ReadResult read = ReadEverything(cfg);
                                       frames = read.frames;
                                       return read.notes;
                                     }),
                                     pristine_frames, frames)
              : Result{Outcome::kFailure, "the case could not be made: " + not_made};
      tally.Add(c, r);
      outcomes.push_back(r.outcome);
    }
  }

  Tally children;
  std::vector<std::string> mismatches;
  for (size_t i : SampleForChildren(outcomes, child_samples)) {
    const Case& c = cases[i];
    ResetCopy(d.pristine, root);
    c.apply(root);
    std::vector<std::string> args = {"data"};
    for (const std::string& o : overrides) args.push_back(o);
    args.insert(args.end(), {"--split", "train"});
    const Result r = RunChild(c, root, args);
    children.Add(c, r);
    if (r.outcome != Outcome::kFailure && r.outcome != outcomes[i])
      mismatches.push_back(StrCat(c.name, ": in-process ", OutcomeName(outcomes[i]), ", `rayfusion data` ", OutcomeName(r.outcome)));
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << tally.Summary(what + " reader") << "\n"
            << children.Summary(what + " `rayfusion data` (child processes)") << "\n"
            << StrCat(what, ": ", seconds, " s") << std::endl;
  for (const std::string& f : tally.failures()) ADD_FAILURE() << what << " reader: " << f;
  for (const std::string& f : children.failures()) ADD_FAILURE() << what << " `rayfusion data`: " << f;
  for (const std::string& m : mismatches) ADD_FAILURE() << what << ": the library and the binary disagree: " << m;
  EXPECT_GE(tally.cases(), min_cases) << "too few cases: is a target missing?";
}

// Each reader as it is, then resized at load (data.resize.factor, the ResizedDataset every reader goes
// through): a bad file must end the same way when the frames are resized.
void FuzzReader(const FuzzDataset& d, uint64_t seed, size_t child_samples, int64_t min_cases = 40) {
  FuzzReaderWith(d, {}, seed, child_samples, min_cases);
  FuzzReaderWith(d, {"data.resize.factor=0.5"}, seed ^ 0x5e5e, 1, min_cases);
}

TEST(ReaderFuzz, ScanNetLayout) {
  testing::TempDir dir;
  FuzzReader(MakeScanNetDataset(dir / "scannet"), 0x5ca1, 4);
}

TEST(ReaderFuzz, Void) {
  testing::TempDir dir;
  FuzzReader(MakeVoidDataset(dir / "void"), 0x701d, 4);
}

TEST(ReaderFuzz, KittiDepthCompletionRawAndOxts) {
  testing::TempDir dir;
  FuzzReader(MakeKittiDataset(dir / "kitti"), 0x1177a, 4);
}

TEST(ReaderFuzz, TumRgbdWithTimestampedListsAndGroundTruth) {
  testing::TempDir dir;
  FuzzReader(MakeTumDataset(dir / "tum"), 0x7a3b, 3, 20);
}

TEST(ReaderFuzz, SevenScenes) {
  testing::TempDir dir;
  FuzzReader(MakeSevenScenesDataset(dir / "sevenscenes"), 0x75ce, 3, 20);
}

TEST(ReaderFuzz, FolderWithMatrixTumAndPerFramePoses) {
  testing::TempDir dir;
  FuzzReader(MakeFolderDataset(dir / "matrix", "matrix"), 0xf01d, 4);
  FuzzReader(MakeFolderDataset(dir / "tum", "tum"), 0x7e5, 1, 10);
  FuzzReader(MakeFolderDataset(dir / "files", "files"), 0xf11e, 1, 20);
}

}  // namespace
}  // namespace rayfusion::fuzz
