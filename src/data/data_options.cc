#include "data/data_options.h"

#include "core/option_binder.h"
#include "data/clip_dataset.h"
#include "data/folder_reader.h"
#include "data/frame_resize.h"
#include "data/kitti_reader.h"
#include "data/prefetch_loader.h"
#include "data/sparse_sampler.h"
#include "data/synthetic_generator.h"
#include "data/tum_reader.h"
#include "data/void_reader.h"

namespace rayfusion {

void DataOptions::Bind(OptionBinder& b) {
  b.Str("data.name", &name, "dataset reader from the dataset registry: scannet | void | kitti | folder | tum | sevenscenes");
  b.Str("data.root", &root, "dataset root folder (relative paths are relative to the working directory)");
  b.Str("data.train_split", &train_split,
        "training split: scannet: split file under data.root (e.g. scannetv2_train.txt; absent = every scene, with "
        "a warning); void: train | test; kitti: a folder under data.root (train | val); tum: a file under a root of "
        "sequences listing sequence folders (as scannet; a single sequence folder: not used); sevenscenes: train | "
        "test (each scene's TrainSplit.txt / TestSplit.txt; empty = every seq-XX); folder: not used");
  b.Str("data.val_split", &val_split, "validation split (same conventions as train_split)");
  b.Str("data.test_split", &test_split, "evaluation split (same conventions as train_split)");
  b.Ints("data.train_frames", &train_frames,
         "[first, end) frame indices of every training sequence, in the recording's order before frame_step "
         "(end 0 = to the last): hold out the rest of one recording for testing", 0, kUnbounded);
  b.Ints("data.val_frames", &val_frames, "[first, end) frame indices of every validation sequence (as train_frames)", 0, kUnbounded);
  b.Ints("data.test_frames", &test_frames, "[first, end) frame indices of every evaluation sequence (as train_frames)", 0, kUnbounded);
  b.Int("data.frame_step", &frame_step, "use every n-th frame of a recording (frames)", 1, 1000);
  b.Int("data.max_frames_per_sequence", &max_frames_per_sequence, "cap on frames read per sequence (0 = all)", 0, kUnbounded);
  b.Int("data.max_sequences", &max_sequences, "cap on sequences read per split (0 = all)", 0, kUnbounded);
  b.Choice("data.bad_frame_policy", &bad_frame_policy,
           "a frame that cannot be used (a missing per-frame file, an unreadable, NaN/inf or non-rigid pose; ScanNet "
           "has such frames): skip (warned, listed in the reader's notes) or error naming the file; truncated or "
           "corrupt images, missing folders or intrinsics are always errors",
           {"skip", "error"});
}

void DeclareDataOptions(OptionBinder& b) {
  DeclareOptions<DataOptions>(b);
  DeclareOptions<ResizeOptions>(b);
  DeclareOptions<VoidOptions>(b);
  DeclareOptions<KittiOptions>(b);
  DeclareOptions<FolderOptions>(b);
  DeclareOptions<TumOptions>(b);
  DeclareOptions<SparseSamplerOptions>(b);
  DeclareOptions<EvalSparseOptions>(b);
  DeclareOptions<ClipOptions>(b);
  DeclareOptions<PrefetchLoaderOptions>(b);
  DeclareOptions<SyntheticOptions>(b);
}

}  // namespace rayfusion
