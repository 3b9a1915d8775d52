#include "data/sequence_dataset.h"

#include "core/config.h"
#include "core/error.h"
#include "core/option_binder.h"
#include "data/data_options.h"
#include "data/folder_reader.h"
#include "data/frame_resize.h"
#include "data/kitti_reader.h"
#include "data/scannet_reader.h"
#include "data/sevenscenes_reader.h"
#include "data/tum_reader.h"
#include "data/void_reader.h"

namespace rayfusion {

const char* SplitName(Split split) {
  switch (split) {
    case Split::kTrain: return "train";
    case Split::kVal: return "val";
    case Split::kTest: return "test";
  }
  return "?";
}

Split ParseSplit(const std::string& name) {
  if (name == "train") return Split::kTrain;
  if (name == "val") return Split::kVal;
  if (name == "test") return Split::kTest;
  Fail("unknown split '", name, "' (train | val | test)");
}

int64_t SequenceDataset::TotalFrames() const {
  int64_t total = 0;
  for (int64_t i = 0; i < NumSequences(); ++i) total += Sequence(i).num_frames;
  return total;
}

namespace {

// The registry's factory of a reader.
template <typename Reader>
std::unique_ptr<SequenceDataset> Open(const Config& cfg, Split split) {
  return std::make_unique<Reader>(cfg, split);
}

}  // namespace

const Registry<std::unique_ptr<SequenceDataset>, Split>& DatasetRegistry() {
  static const auto* registry = [] {
    auto* r = new Registry<std::unique_ptr<SequenceDataset>, Split>("dataset");
    // Built-in readers are added here, explicitly (see readers.cmake).
    r->Add("scannet", "ScanNetV2 export (scans/<scene>/{color,depth,pose,intrinsic}); also the synthetic data", &Open<ScanNetReader>);
    r->Add("void", "VOID void_<N> list files (data.void.density)", &Open<VoidReader>);
    r->Add("kitti", "KITTI depth completion + raw colour, calibration and OXTS poses", &Open<KittiReader>);
    r->Add("folder", "a user's recording: K.txt, rgb/, sparse/, optional gt/ and poses", &Open<FolderReader>);
    r->Add("tum", "TUM RGB-D benchmark sequence(s): rgb.txt, depth.txt, groundtruth.txt (data.tum.*)", &Open<TumReader>);
    r->Add("sevenscenes", "Microsoft 7-Scenes scene(s): seq-XX/frame-XXXXXX.{color,depth}.png, .pose.txt, Train/TestSplit.txt", &Open<SevenScenesReader>);
    return r;
  }();
  return *registry;
}

std::unique_ptr<SequenceDataset> BuildDataset(const Config& cfg, Split split) {
  // data.resize is checked before the reader indexes its files, and applied here for every reader alike.
  const ResizeOptions resize = ReadOptions<ResizeOptions>(cfg);
  std::unique_ptr<SequenceDataset> dataset = DatasetRegistry().Build(ReadOptions<DataOptions>(cfg).name, cfg, split);
  if (!resize.enabled()) return dataset;
  return std::make_unique<ResizedDataset>(std::move(dataset), resize);
}

}  // namespace rayfusion
