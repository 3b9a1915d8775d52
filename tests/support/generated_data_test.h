// A test fixture whose suite shares one synthetic dataset (the generator's ScanNet-layout files), made once
// by SetUpTestSuite and removed by TearDownTestSuite. Not part of the library.
//
//   class ClipDatasetTest : public testing::GeneratedDataTest<ClipDatasetTest> {
//    public:
//     static SyntheticOptions DataOptions() { return testing::SmallSyntheticOptions(2, 6); }
//   };
//
// data_root() is the dataset's folder; dataset() its train split read by the scannet reader (opened on first
// use, from the thread of the test body).
#pragma once

#include <gtest/gtest.h>

#include <filesystem>
#include <memory>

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

}  // namespace rayfusion::testing
