#include "data/prefetch_loader.h"

#include <chrono>
#include <filesystem>
#include <set>

#include "config/config_tree.h"
#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "support/generated_data_test.h"
#include "support/pipeline_test_dataset.h"
#include "support/testing.h"

namespace rayfusion {
namespace {

using ClipKey = std::pair<std::string, int64_t>;  // (sequence, first frame)

class PrefetchLoaderTest : public testing::GeneratedDataTest<PrefetchLoaderTest> {
 public:
  static SyntheticOptions DataOptions() { return testing::SmallSyntheticOptions(/*train=*/3, /*frames=*/5, 32, 24); }

 protected:
  static ClipDataset Clips(const SequenceDataset& dataset) {
    ClipOptions o;
    o.length = 2;
    o.stride = 1;
    SparseSamplerOptions s;
    s.num_points = 20;
    return ClipDataset(dataset, SparseSampler(s), o);  // 3 sequences x 4 clips
  }
  static PrefetchLoaderOptions Options(int workers) {
    PrefetchLoaderOptions o;
    o.num_workers = workers;
    o.prefetch_batches = 2;
    o.batch_size = 5;
    o.seed = 3;
    return o;
  }
  // (sequence, first frame) of every clip of an epoch, in order.
  static std::vector<std::pair<std::string, int64_t>> Epoch(PrefetchLoader& loader, int64_t epoch) {
    std::vector<std::pair<std::string, int64_t>> seen;
    loader.StartEpoch(epoch);
    while (auto batch = loader.Next()) {
      EXPECT_EQ(batch->size(), 2u) << "T steps";
      for (int64_t b = 0; b < (*batch)[0].size(); ++b)
        seen.emplace_back((*batch)[0].sequence_ids[b], (*batch)[0].frame_indices[b]);
    }
    return seen;
  }
};

TEST_F(PrefetchLoaderTest, EveryClipOncePerEpochInABoundedWindow) {
  const ClipDataset clips = Clips(dataset());
  ASSERT_EQ(clips.NumClips(), 12);
  PrefetchLoader loader(clips, Options(2));
  const auto seen = Epoch(loader, 0);
  EXPECT_EQ(loader.NumBatches(), 3);  // 5 + 5 + 2
  EXPECT_EQ(seen.size(), 12u);
  EXPECT_EQ(std::set<ClipKey>(seen.begin(), seen.end()).size(), 12u);
  EXPECT_GE(loader.PeakBatchesAhead(), 1);
  EXPECT_LE(loader.PeakBatchesAhead(), 2) << "never more than data.loader.prefetch batches ahead";
  EXPECT_FALSE(loader.Next().has_value()) << "stays at the end";
}

TEST_F(PrefetchLoaderTest, SameOrderWithAnyNumberOfWorkersNewShuffleEachEpoch) {
  const ClipDataset clips = Clips(dataset());
  PrefetchLoader sync(clips, Options(0)), threaded(clips, Options(3));
  const auto a0 = Epoch(sync, 0), b0 = Epoch(threaded, 0), a1 = Epoch(sync, 1);
  EXPECT_EQ(a0, b0);
  EXPECT_NE(a0, a1);
  EXPECT_EQ(a1.size(), 12u);
  // Same batch contents too (sparse samples and augmentation are seeded per epoch and clip).
  sync.StartEpoch(2);
  threaded.StartEpoch(2);
  const auto x = sync.Next(), y = threaded.Next();
  ASSERT_TRUE(x && y);
  EXPECT_TRUE(torch::equal((*x)[1].sparse_depth_m, (*y)[1].sparse_depth_m));
  EXPECT_TRUE(torch::equal((*x)[0].rgb, (*y)[0].rgb));
}

TEST_F(PrefetchLoaderTest, ShardsSplitTheBatchesBetweenRanks) {
  const ClipDataset clips = Clips(dataset());
  PrefetchLoaderOptions o = Options(1);
  o.batch_size = 2;  // 6 batches
  o.world_size = 2;
  std::vector<std::pair<std::string, int64_t>> all;
  for (int rank = 0; rank < 2; ++rank) {
    o.rank = rank;
    PrefetchLoader loader(clips, o);
    const auto seen = Epoch(loader, 0);
    EXPECT_EQ(loader.NumBatches(), 3);
    all.insert(all.end(), seen.begin(), seen.end());
  }
  EXPECT_EQ(std::set<ClipKey>(all.begin(), all.end()).size(), 12u)
      << "ranks take disjoint batches covering the epoch";
  o.world_size = 5;  // 6 batches over 5 ranks: 1 each, equal counts
  o.rank = 4;
  PrefetchLoader uneven(clips, o);
  uneven.StartEpoch(0);
  EXPECT_EQ(uneven.NumBatches(), 1);
  o.rank = 5;
  EXPECT_THROW(PrefetchLoader(clips, o), Error);
}

TEST_F(PrefetchLoaderTest, WorkerErrorReachesTheConsumerNamingTheFile) {
  testing::TempDir broken;
  GenerateSyntheticDataset(testing::SmallSyntheticOptions(1, 4, 32, 24), broken.path());
  const std::filesystem::path bad = broken / "scans/synth_train_000/depth/2.png";
  testing::WriteFile(bad, "not a png");
  const auto dataset = testing::OpenGenerated(broken.path());
  const ClipDataset clips = Clips(*dataset);
  for (int workers : {0, 2}) {
    PrefetchLoaderOptions o = Options(workers);
    o.batch_size = 1;
    PrefetchLoader loader(clips, o);
    loader.StartEpoch(0);
    try {
      while (loader.Next()) {
      }
      FAIL() << "a corrupt file must reach the consumer";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(bad.string()), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("synth_train_000"), std::string::npos) << e.what();
    }
    EXPECT_FALSE(loader.Next().has_value()) << "the epoch ends with the error";
  }
}

TEST_F(PrefetchLoaderTest, DestructionMidEpochJoinsCleanly) {
  const ClipDataset clips = Clips(dataset());
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < 5; ++i) {
    PrefetchLoaderOptions o = Options(4);
    o.batch_size = 1;
    PrefetchLoader loader(clips, o);
    loader.StartEpoch(0);
    ASSERT_TRUE(loader.Next().has_value());
    if (i % 2) loader.StartEpoch(1);  // restarting mid-epoch also stops the old workers
  }
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(), 30.0);
}

TEST(PrefetchLoaderOptions, FromConfig) {
  Config cfg = DefaultConfig();
  cfg.Set("data.loader.num_workers", int64_t{3});
  cfg.Set("data.loader.prefetch", int64_t{7});
  cfg.Set("train.batch_size", int64_t{6});
  cfg.Set("system.seed", int64_t{42});
  const PrefetchLoaderOptions o = ReadOptions<PrefetchLoaderOptions>(cfg);
  EXPECT_EQ(o.num_workers, 3);
  EXPECT_EQ(o.prefetch_batches, 7);
  EXPECT_EQ(o.batch_size, 6);
  EXPECT_EQ(o.seed, 42u);
}

}  // namespace
}  // namespace rayfusion
