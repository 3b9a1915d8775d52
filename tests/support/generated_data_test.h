// A test fixture whose suite shares one synthetic dataset (the generator's ScanNet-layout files), made once
// by SetUpTestSuite and removed by TearDownTestSuite. Not part of the library.
//
//   class ClipDatasetTest : public testing::GeneratedDataTest<ClipDatasetTest> {
//    public:
//     static SyntheticOptions DataOptions() { return testing::SmallSyntheticOptions(2, 6); }
//   };
//
// data_root() is the dataset's folder; dataset() its train split read by the scannet reader (opened on first
// use, from the thread of the test body). Below, the data and config overrides of the training tests.
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "data/sequence_dataset.h"
#include "data/synthetic_generator.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"

namespace rayfusion::testing {

template <typename Suite>
class GeneratedDataTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = std::make_unique<TempDir>();
    GenerateSyntheticDataset(Suite::DataOptions(), dir_->path());
  }
  static void TearDownTestSuite() {
    dataset_.reset();
    dir_.reset();
  }

  static const std::filesystem::path& data_root() { return dir_->path(); }
  static const SequenceDataset& dataset() {
    if (!dataset_) dataset_ = OpenGenerated(dir_->path());
    return *dataset_;
  }

 private:
  static inline std::unique_ptr<TempDir> dir_;
  static inline std::unique_ptr<SequenceDataset> dataset_;
};

// The training tests' data: two training scenes and one validation scene of `frames` frames, 3 objects each.
inline SyntheticOptions TinyTrainingOptions(int64_t frames) {
  SyntheticOptions o = TinySyntheticOptions(2, 1, 0, frames);
  o.num_objects = 3;
  return o;
}

// Config overrides that train on such data at `root` in seconds: 2-frame clips from every frame, 40 sparse
// points, a small depth range and refinement, 1 thread, a log record every step, a checkpoint every 2 steps,
// validation only at the end (2 frames), warnings only; then `extra` (a later override wins).
inline std::vector<std::string> TinyTrainingOverrides(const std::filesystem::path& root,
                                                      const std::vector<std::string>& extra) {
  std::vector<std::string> o = {"data.name=scannet",
                                "data.root=" + root.string(),
                                "data.train_split=scannetv2_train.txt",
                                "data.val_split=scannetv2_val.txt",
                                "data.sparse.num_points=40",
                                "data.clip.length=2",
                                "data.clip.stride=1",
                                "data.loader.num_workers=1",
                                "model.depth_max_m=8",
                                "model.spn.iterations=2",
                                "system.threads=1",
                                "train.log_every_steps=1",
                                "train.val_every_steps=0",
                                "train.val_max_frames=2",
                                "train.checkpoint_every_steps=2",
                                "system.log_level=warn"};
  o.insert(o.end(), extra.begin(), extra.end());
  return o;
}

}  // namespace rayfusion::testing
