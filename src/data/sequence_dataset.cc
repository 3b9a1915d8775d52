#include "data/sequence_dataset.h"

#include "core/config.h"

namespace rayfusion {

const char* SplitName(Split split) {
  switch (split) {
    case Split::kTrain: return "train";
    case Split::kVal: return "val";
    case Split::kTest: return "test";
  }
  return "?";
}

int64_t SequenceDataset::TotalFrames() const {
  int64_t total = 0;
  for (int64_t i = 0; i < NumSequences(); ++i) total += Sequence(i).num_frames;
  return total;
}

const Registry<std::unique_ptr<SequenceDataset>, Split>& DatasetRegistry() {
  static const auto* registry = [] {
    auto* r = new Registry<std::unique_ptr<SequenceDataset>, Split>("dataset");
    // Built-in readers are added here, explicitly (see readers.cmake).
    return r;
  }();
  return *registry;
}

std::unique_ptr<SequenceDataset> BuildDataset(const Config& cfg, Split split) {
  return DatasetRegistry().Build(cfg.GetString("data.name"), cfg, split);
}

}  // namespace rayfusion
