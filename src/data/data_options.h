// The data layer's options (core/option_binder.h): DataOptions, the data.* keys that choose the dataset and
// cut it, and DeclareDataOptions, which lists every group of the layer (data.*, synthetic.*) for the config
// tree (config/config_tree.h). The readers' own keys bind next to each reader, the pipeline's next to each
// stage.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace rayfusion {

class OptionBinder;

struct DataOptions {
  std::string name = "scannet";  // the dataset registry's reader (data/sequence_dataset.h)
  std::string root = "data/synthetic";
  std::string train_split = "train";
  std::string val_split = "val";
  std::string test_split = "test";
  std::vector<int64_t> train_frames = {0, 0};  // [first, end) of every sequence; end 0 = to the last
  std::vector<int64_t> val_frames = {0, 0};
  std::vector<int64_t> test_frames = {0, 0};
  int64_t frame_step = 1;
  int64_t max_frames_per_sequence = 0;  // 0 = all
  int64_t max_sequences = 0;            // 0 = all
  std::string bad_frame_policy = "skip";  // skip | error
  void Bind(OptionBinder& b);
};

// Declares data.* and synthetic.*: DataOptions, the load-time resize, each reader's keys, the sparse
// policies, clips and augmentation, the loader and the synthetic generator.
void DeclareDataOptions(OptionBinder& b);

}  // namespace rayfusion
