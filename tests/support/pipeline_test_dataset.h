// Test support for the pipeline tests: the synthetic generator's files (ScanNet export layout) opened with
// the project's scannet reader, and small generator options. Not part of the library.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "config/config_tree.h"
#include "core/config.h"
#include "data/sequence_dataset.h"
#include "data/synthetic_generator.h"

namespace rayfusion::testing {

// The generator's output at `root`, read by the project's scannet reader (data.name=scannet), one split.
inline std::unique_ptr<SequenceDataset> OpenGenerated(const std::filesystem::path& root, Split split = Split::kTrain) {
  Config cfg = DefaultConfig();
  cfg.Set("data.name", std::string("scannet"));
  cfg.Set("data.root", root.string());
  cfg.Set("data.train_split", std::string("scannetv2_train.txt"));
  cfg.Set("data.val_split", std::string("scannetv2_val.txt"));
  cfg.Set("data.test_split", std::string("scannetv2_test.txt"));
  return BuildDataset(cfg, split);
}

// Small, fast generator options for tests: `train`, `val` and `test` scenes of `frames` frames each.
inline SyntheticOptions TinySyntheticOptions(int64_t train, int64_t val, int64_t test, int64_t frames, int width_px = 48,
                                             int height_px = 32) {
  SyntheticOptions o;
  o.num_train_sequences = train;
  o.num_val_sequences = val;
  o.num_test_sequences = test;
  o.frames_per_sequence = frames;
  o.width_px = width_px;
  o.height_px = height_px;
  return o;
}

// As above with one test scene, no validation scene and a shorter camera step.
inline SyntheticOptions SmallSyntheticOptions(int64_t train, int64_t frames, int width_px = 64, int height_px = 48) {
  SyntheticOptions o = TinySyntheticOptions(train, 0, 1, frames, width_px, height_px);
  o.step_m = 0.08;
  return o;
}

}  // namespace rayfusion::testing
