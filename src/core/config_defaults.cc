// The one commented tree of defaults. Every option the project reads is declared here, with its unit.
// YAML files under configs/ override these; `key.sub=value` on the command line overrides both.
// Keep sections in pipeline order: system, data, synthetic, model, train, eval, infer.
#include "core/config.h"
#include "core/renamed_config_keys.h"

namespace rayfusion {

namespace {

// Typed declaration helpers: a bare literal would convert ambiguously into the value variant.
struct Declarer {
  Config& cfg;
  void Bool(const std::string& key, bool v, const std::string& doc) { cfg.Declare(key, v, doc); }
  void Int(const std::string& key, int64_t v, const std::string& doc, double lo, double hi) {
    cfg.Declare(key, v, doc, lo, hi);
  }
  void Real(const std::string& key, double v, const std::string& doc, double lo, double hi) {
    cfg.Declare(key, v, doc, lo, hi);
  }
  void Str(const std::string& key, const std::string& v, const std::string& doc) {
    cfg.Declare(key, v, doc);
  }
  void Choice(const std::string& key, const std::string& v, const std::string& doc,
              std::vector<std::string> choices) {
    cfg.DeclareChoice(key, v, doc, std::move(choices));
  }
  void Ints(const std::string& key, std::vector<int64_t> v, const std::string& doc, double lo, double hi) {
    cfg.Declare(key, std::move(v), doc, lo, hi);
  }
  void Reals(const std::string& key, std::vector<double> v, const std::string& doc, double lo, double hi) {
    cfg.Declare(key, std::move(v), doc, lo, hi);
  }
  void Strs(const std::string& key, std::vector<std::string> v, const std::string& doc) {
    cfg.Declare(key, std::move(v), doc);
  }
};

constexpr double kBig = 1e12;

void DeclareSystem(Declarer& d) {
  d.Int("system.threads", 0, "intra-op CPU threads for LibTorch (at::set_num_threads); 0 = all cores", 0, 1024);
  d.Choice("system.device", "cpu", "device to run on; cuda needs a CUDA build of LibTorch", {"cpu", "cuda"});
  d.Int("system.seed", 0, "seed for every random choice (sparse sampling, augmentation, init)", 0, 4294967295.0);
  d.Choice("system.cpu_allocator", "caching",
           "LibTorch CPU allocator: caching keeps large blocks (>= 1 MiB, huge pages) for reuse, so a step "
           "does not re-fault its memory every frame (src/core/cpu_allocator.h); default = c10's malloc-based one. "
           "Takes effect at the start of a process",
           {"caching", "default"});
  d.Int("system.cpu_allocator_slack_mib", 32,
        "caching allocator: free blocks kept beyond the peak of live blocks, MiB", 0, 1048576);
  d.Bool("system.cpu_training_kernels", true,
         "train through the hand-written CPU kernels with hand-written gradients (src/models/kernel_autograd.h) "
         "where they apply; false = LibTorch's ops, as eager PyTorch runs them");
  d.Choice("system.precision", "fp32",
           "arithmetic of the convolutions and linears (src/models/compute_precision.h): bf16 runs them through "
           "oneDNN's bf16 kernels (needs AVX-512; fast with AVX-512 BF16 or AMX, see rayfusion info), with fp32 "
           "inputs, outputs, weights, normalisation, softmax, losses and optimiser; auto = bf16 where the CPU "
           "has native bf16, else fp32",
           {"fp32", "bf16", "auto"});
  d.Choice("system.log_level", "info", "spdlog level", {"trace", "debug", "info", "warn", "error"});
}

void DeclareData(Declarer& d) {
  d.Str("data.name", "scannet", "dataset reader from the dataset registry: scannet | void | kitti | folder | tum | sevenscenes");
  d.Str("data.root", "data/synthetic", "dataset root folder (relative paths are relative to the working directory)");
  d.Str("data.train_split", "train",
        "training split: scannet: split file under data.root (e.g. scannetv2_train.txt; absent = every scene, with "
        "a warning); void: train | test; kitti: a folder under data.root (train | val); tum: a file under a root of "
        "sequences listing sequence folders (as scannet; a single sequence folder: not used); sevenscenes: train | "
        "test (each scene's TrainSplit.txt / TestSplit.txt; empty = every seq-XX); folder: not used");
  d.Str("data.val_split", "val", "validation split (same conventions as train_split)");
  d.Str("data.test_split", "test", "evaluation split (same conventions as train_split)");
  d.Ints("data.train_frames", {0, 0},
         "[first, end) frame indices of every training sequence, in the recording's order before frame_step "
         "(end 0 = to the last): hold out the rest of one recording for testing", 0, kBig);
  d.Ints("data.val_frames", {0, 0}, "[first, end) frame indices of every validation sequence (as train_frames)", 0, kBig);
  d.Ints("data.test_frames", {0, 0}, "[first, end) frame indices of every evaluation sequence (as train_frames)", 0, kBig);
  d.Int("data.frame_step", 1, "use every n-th frame of a recording (frames)", 1, 1000);
  d.Int("data.max_frames_per_sequence", 0, "cap on frames read per sequence (0 = all)", 0, kBig);
  d.Int("data.max_sequences", 0, "cap on sequences read per split (0 = all)", 0, kBig);
  d.Choice("data.bad_frame_policy", "skip",
           "a frame that cannot be used (a missing per-frame file, an unreadable, NaN/inf or non-rigid pose; ScanNet "
           "has such frames): skip (warned, listed in the reader's notes) or error naming the file; truncated or "
           "corrupt images, missing folders or intrinsics are always errors",
           {"skip", "error"});
  // Applied by BuildDataset to every reader's frames (src/data/frame_resize.h): a factor or a target size.
  d.Real("data.resize.factor", 1.0,
         "scale every frame at load by this ratio: round(W*f) x round(H*f) pixels, K scaled with the pixel-centre "
         "convention (0.5 = half width and height; 1 = off; not with data.resize.height/width)", 1e-3, 4.0);
  d.Int("data.resize.height", 0, "resize every frame at load to this height in pixels (0 = off; set with data.resize.width)",
        0, 100000);
  d.Int("data.resize.width", 0, "resize every frame at load to this width in pixels (0 = off; set with data.resize.height)",
        0, 100000);

  d.Int("data.void.density", 1500, "VOID variant: number of sparse points (150 | 500 | 1500)", 150, 1500);
  d.Str("data.kitti.raw_root", "",
        "KITTI raw root (date folders with colour, oxts, calibration); empty = <data.root>/raw, or <data.root> "
        "itself when it holds the date folders");
  d.Strs("data.kitti.cameras", {"image_02", "image_03"}, "KITTI cameras to read (image_02 = left colour, image_03 = right)");
  d.Real("data.folder.sparse_scale", 1000.0, "folder reader: sparse png value per metre (1000 = mm, 256 = KITTI/VOID)", 1e-6, kBig);
  d.Real("data.folder.gt_scale", 1000.0, "folder reader: ground-truth png value per metre", 1e-6, kBig);
  d.Choice("data.folder.pose_format", "auto", "folder reader poses.txt format: auto | matrix (16 numbers a line) | tum (t x y z qx qy qz qw)",
           {"auto", "matrix", "tum"});
  d.Choice("data.tum.camera", "auto",
           "TUM RGB-D intrinsics at 640x480 (the benchmark's published pinhole values, depth registered to colour): "
           "fr1 (517.3, 516.5, 318.6, 255.3) | fr2 (520.9, 521.0, 325.1, 249.7) | fr3 (535.4, 539.2, 320.1, 247.6) | "
           "ros (525, 525, 319.5, 239.5) | auto (from 'freiburg1/2/3' in the sequence folder's name); fx fy cx cy in pixels",
           {"auto", "fr1", "fr2", "fr3", "ros"});
  d.Str("data.tum.k_file", "",
        "TUM: a K.txt (3x3, pixels, at the images' resolution; relative to the working directory) used instead of "
        "data.tum.camera (leave that at auto)");
  d.Real("data.tum.max_time_diff_s", 0.02,
         "TUM: a depth frame is paired with the colour frame of nearest timestamp within this many seconds "
         "(one-to-one, as the benchmark's associate.py; its default 0.02 s)", 1e-6, 10.0);
  d.Real("data.tum.max_pose_gap_s", 0.1,
         "TUM: the two groundtruth.txt poses around a depth timestamp may be at most this many seconds apart for the "
         "pose to be interpolated (else the frame is skipped)", 1e-6, 1e6);
  d.Real("data.tum.depth_scale", 5000.0, "TUM: depth png value per metre (the benchmark: 5000)", 1e-6, kBig);

  d.Choice("data.sparse.policy", "random_points",
           "sparse input policy: dataset (the dataset's own sparse maps) | random_points (N valid GT pixels) | "
           "density (a percentage of valid GT pixels) | scanlines (LiDAR-like rows)",
           {"dataset", "random_points", "density", "scanlines"});
  d.Int("data.sparse.num_points", 300, "random_points: samples per frame (paper ScanNet: 300)", 1, kBig);
  d.Real("data.sparse.density_percent", 1.0, "density: percent of valid GT pixels kept", 0.0001, 100.0);
  d.Int("data.sparse.num_lines", 64, "scanlines: number of LiDAR beams (image rows sampled)", 1, 4096);
  d.Real("data.sparse.line_keep_fraction", 0.25, "scanlines: fraction of pixels kept along each beam", 0.0001, 1.0);
  d.Choice("data.eval_sparse.policy", "same", "sparse policy at evaluation: same (as data.sparse) or one of its policies",
           {"same", "dataset", "random_points", "density", "scanlines"});
  d.Int("data.eval_sparse.num_points", 300, "eval random_points: samples per frame", 1, kBig);
  d.Real("data.eval_sparse.density_percent", 1.0, "eval density: percent of valid GT pixels kept", 0.0001, 100.0);

  d.Int("data.clip.length", 3, "frames per training clip (T)", 1, 1000);
  d.Int("data.clip.stride", 1, "frames between the starts of consecutive training clips", 1, 100000);
  d.Int("data.augment.crop_height", 0, "random crop height in pixels (0 = no crop; paper: 384 ScanNet/VOID, 240 KITTI)", 0, 100000);
  d.Int("data.augment.crop_width", 0, "random crop width in pixels (0 = no crop; paper: 512 ScanNet/VOID, 1216 KITTI)", 0, 100000);
  d.Bool("data.augment.hflip", true, "random horizontal flip of a whole clip (pose conjugated by the mirror)");
  d.Real("data.augment.color_jitter", 0.2, "max relative brightness/contrast/saturation change (0 = off)", 0.0, 1.0);
  d.Real("data.augment.fused_sparse_drop", 0.0,
         "probability that a fused frame (a clip's frames after the first) keeps only fused_sparse_keep of its "
         "sparse samples, so that training rewards depth taken from the fused state (0 = off)", 0.0, 1.0);
  d.Real("data.augment.fused_sparse_keep", 0.2, "share of its sparse samples a thinned fused frame keeps", 1e-6, 1.0);
  d.Int("data.loader.num_workers", 2, "background threads that read and prepare clips", 0, 64);
  d.Int("data.loader.prefetch", 4, "prepared batches kept ready ahead of the training step", 1, 1024);
}

void DeclareSynthetic(Declarer& d) {
  d.Int("synthetic.num_train_sequences", 8, "procedural rooms written to the train split", 0, 100000);
  d.Int("synthetic.num_test_sequences", 2, "procedural rooms (different scenes) written to the test split", 0, 100000);
  d.Int("synthetic.num_val_sequences", 1, "procedural rooms written to the val split", 0, 100000);
  d.Int("synthetic.frames_per_sequence", 40, "frames rendered per room", 1, 100000);
  d.Int("synthetic.height", 240, "rendered image height in pixels", 16, 10000);
  d.Int("synthetic.width", 320, "rendered image width in pixels", 16, 10000);
  d.Real("synthetic.hfov_deg", 70.0, "horizontal field of view in degrees", 10.0, 170.0);
  d.Real("synthetic.step_m", 0.05, "camera travel between consecutive frames in metres", 0.0, 10.0);
  d.Real("synthetic.room_min_m", 3.0, "smallest room side in metres", 1.0, 100.0);
  d.Real("synthetic.room_max_m", 6.0, "largest room side in metres", 1.0, 100.0);
  d.Int("synthetic.num_objects", 8, "boxes, spheres and cylinders placed per room", 0, 1000);
  d.Int("synthetic.seed", 7, "seed of the scene and trajectory generator", 0, 4294967295.0);
}

void DeclareModel(Declarer& d) {
  d.Str("model.name", "rayfusion",
        "model from the model registry: rayfusion | rayfusion_no_spn | rayfusion_single_view | rayfusion_no_fusion | rayfusion_convgru");
  d.Int("model.num_planes", 16, "D, depth hypothesis planes (paper: 16)", 2, 512);
  d.Real("model.depth_min_m", 0.001, "d_min, depth of plane 0 in metres (paper ScanNet/VOID 0.001, KITTI 0.1)", 0.0, 1e6);
  d.Real("model.depth_max_m", 10.0, "d_max, depth of plane D-1 in metres (paper ScanNet 10, VOID 6, KITTI 90)", 1e-3, 1e6);
  d.Choice("model.pad_mode", "pad", "inputs whose size is not a multiple of 4: pad (replicate, output cropped back) or error",
           {"pad", "error"});

  d.Ints("model.cost_volume.encoder_channels", {32, 64, 128}, "2D RGB-D encoder channels at 1/1, 1/2, 1/4 (CostDCNet: 64, 96, 128; 32 at full resolution for CPU speed)", 1, 4096);
  d.Int("model.cost_volume.image_feature_channels", 16, "channels each encoder scale contributes to the feature volume", 1, 4096);
  d.Ints("model.cost_volume.unet_channels", {32, 48, 72, 96}, "3D U-Net feature maps per level (CostDCNet f_maps 32, 48, 64, 80; sized to the paper's 1.03 M base)", 1, 4096);
  d.Int("model.cost_volume.out_channels", 32, "C, channels of the cost volume (fusion works on C-channel tokens)", 1, 4096);
  d.Int("model.cost_volume.encoder_blocks", 1, "residual blocks per 2D encoder stage (CostDCNet-style ResNet: 1 here, 2 in a ResNet-18)", 1, 16);
  d.Choice("model.cost_volume.encoder_depth_input", "metres",
           "units of the sparse depth channel the 2D encoder reads beside RGB: metres, or normalized (divided by "
           "model.depth_max_m; learns real data far slower, README \"Real data\")",
           {"metres", "normalized"});
  d.Bool("model.cost_volume.plane_depth_channel", false,
         "add each plane's depth (encoder depth units) as one more channel of the U-Net's input volume, so "
         "broadcast image features can be compared with the plane they sit on");
  d.Choice("model.cost_volume.sparse_downsample", "unshuffle",
           "bringing full-resolution occupancy/residual to 1/4: unshuffle (4x4 block -> 16 channels) or pool",
           {"unshuffle", "pool"});

  d.Int("model.fusion.heads", 4, "attention heads of ray self- and cross-attention", 1, 64);
  d.Int("model.fusion.ffn_channels", 128, "hidden channels of the feed-forward after attention (0 = none)", 0, 4096);
  d.Int("model.fusion.conv_layers", 2, "3D conv layers applied to both volumes before attention", 0, 16);
  d.Real("model.fusion.dropout", 0.0, "attention dropout probability (training only)", 0.0, 1.0);
  // Both on since 2026-12-17 (README "Real data": fused 26.1 mm against single-view 28.9 on the real walk).
  d.Bool("model.fusion.previous_residual", true,
         "add a same-plane linear path from the aligned previous ray (W SA_{t-1}) to the cross-attention's residual");
  d.Bool("model.fusion.gated", true,
         "cross-attention as SA_t + g * Attn(...) with a per-channel gate g starting at 0 (no norm after): the "
         "fused path starts as the single-view path and takes from the previous frame what training finds helps");

  d.Int("model.spn.iterations", 18, "NLSPN propagation iterations (paper/NLSPN: 18)", 0, 1000);
  d.Int("model.spn.channels", 52, "channels of the shallow 2D convs estimating affinities and offsets", 1, 4096);
  d.Real("model.spn.gamma_init", 0.5, "TGASS normaliser gamma, initial value (learnable)", 1e-3, 100.0);
  d.Bool("model.spn.reset_sparse", true, "re-impose the sparse depth at its pixels after every iteration");
  d.Int("model.spn.support_window_px", 17,
        "keep the refined depth within the range of D_t and the sparse samples over this odd window around each "
        "pixel (0 = off): no pixel extrapolated towards d_min by negative affinities", 0, 255);
  d.Choice("model.spn.guidance", "normalized",
           "what the affinity convs read: normalized (RGB, depth / mean depth, confidence, sparse / mean depth) or plain "
           "(RGB, depth in metres, confidence, sparse depth in metres)",
           {"normalized", "plain"});
  d.Choice("model.spn.confidence", "max_prob", "confidence from P_t: max_prob (max_i P_i) or two_plane (mass on planes around D_t)",
           {"max_prob", "two_plane"});
}

void DeclareTrain(Declarer& d) {
  d.Int("train.epochs", 30, "passes over the training clips", 1, 1000000);
  d.Int("train.max_steps", 0, "stop after this many optimiser steps (0 = run all epochs)", 0, kBig);
  d.Real("train.max_time_s", 0.0, "stop (with a checkpoint) after this wall time in seconds (0 = no limit)", 0.0, kBig);
  d.Int("train.batch_size", 4, "clips per optimiser step, all ranks together (paper: 4)", 1, 4096);
  d.Real("train.lr", 1e-3, "AdamW learning rate (paper: 1e-3)", 0.0, 10.0);
  d.Real("train.weight_decay", 1e-4, "AdamW weight decay (paper: 1e-4)", 0.0, 10.0);
  d.Ints("train.lr_milestones", {10, 15, 20, 25}, "epochs at which the learning rate is multiplied by lr_gamma", 0, 1000000);
  d.Real("train.lr_gamma", 0.5, "learning-rate factor at each milestone (paper: 0.5)", 0.0, 1.0);
  d.Choice("train.lr_schedule", "multistep",
           "multistep (paper: x lr_gamma at each of lr_milestones) | cosine (half a cosine from lr to lr * "
           "lr_min_factor over the run's budget: max_steps, epochs or max_time_s, whichever ends it first)",
           {"multistep", "cosine"});
  d.Real("train.lr_min_factor", 0.01, "cosine schedule: the final rate as a fraction of train.lr", 0.0, 1.0);
  d.Real("train.lr_decay_start", 0.0,
         "cosine schedule: share of the run's budget trained at train.lr before the cosine decay begins", 0.0, 0.999);
  d.Int("train.lr_warmup_steps", 0, "linear ramp of the rate from lr / N to lr over the first N steps (0 = none)", 0, kBig);
  d.Real("train.ema_decay", 0.995,
         "keep an exponential moving average of the weights with this decay per step (0 = off; 0.995 averages "
         "about the last 200 steps); saved in checkpoints as their averaged weights, which validation, best.pt "
         "and eval.weights=averaged use (README Real data: 32.4 -> 28.4 mm on the held-out frames of one run)",
         0.0, 0.99999);
  d.Real("train.grad_clip_norm", 0.0, "clip the global gradient norm to this value (0 = off)", 0.0, kBig);
  d.Bool("train.detach_state", false, "detach the fused state between the frames of a clip (truncate backprop through time)");
  d.Choice("train.recompute", "none",
           "with the state not detached: frame = keep only each frame's inputs and run it again in backward "
           "(the memory of about one frame for one more forward per frame) | none = keep the clip's graph "
           "(train/clip_step.h; a detached state always frees each frame's graph at once)",
           {"none", "frame"});
  d.Real("train.loss.l1_weight", 1.0, "weight of L1 on the regressed depth D_t", 0.0, kBig);
  d.Real("train.loss.ce_weight", 1.0, "weight of the soft-label cross-entropy on P_t", 0.0, kBig);
  d.Real("train.loss.spn_l1_weight", 1.0, "weight of L1 on the refined depth D'_t", 0.0, kBig);
  d.Int("train.log_every_steps", 10, "steps between progress lines / JSONL log records", 1, kBig);
  d.Int("train.val_every_steps", 200, "steps between validations (0 = only at the end)", 0, kBig);
  d.Int("train.val_max_frames", 50, "frames evaluated per validation (0 = whole split)", 0, kBig);
  d.Int("train.checkpoint_every_steps", 100, "steps between periodic checkpoints", 1, kBig);
  // Distributed data-parallel training (rayfusion train --nproc N, or RANK / WORLD_SIZE / MASTER_ADDR /
  // MASTER_PORT in the environment) on c10d Gloo. train.batch_size stays the global batch: each rank takes
  // batch_size / world_size clips per step.
  d.Real("train.distributed.timeout_s", 60.0,
         "distributed: seconds a rank waits for the others (rendezvous and every collective) before failing", 1.0, kBig);
  d.Real("train.distributed.main_wait_s", 3600.0,
         "distributed: seconds ranks > 0 wait for rank 0's validation and final checkpoint (rank 0 dying ends the "
         "wait at once)", 1.0, kBig);
  d.Bool("train.distributed.sync_batchnorm", true,
         "distributed: BatchNorm statistics over the global batch (N ranks x b clips train like one process with "
         "N*b); false = per rank, saving one all-reduce per BatchNorm layer and pass");
}

void DeclareEval(Declarer& d) {
  d.Choice("eval.units", "auto", "metric units: auto (mm & 1/km for void/kitti, m & 1/m otherwise) | mm | m", {"auto", "mm", "m"});
  d.Real("eval.depth_min_m", 0.0, "GT depths at or below this are not evaluated, metres (paper VOID 0.2)", 0.0, 1e6);
  d.Real("eval.depth_max_m", 10.0, "GT depths above this are not evaluated, metres (paper VOID 5, ScanNet 10, KITTI 1e6)", 1e-6, 1e7);
  d.Choice("eval.weights", "averaged",
           "weights eval, infer and export load from a checkpoint: averaged (the weight average of "
           "train.ema_decay where the checkpoint has one, else the trained weights) | trained",
           {"averaged", "trained"});
  d.Int("eval.max_frames", 0, "frames evaluated per sequence (0 = all)", 0, kBig);
  d.Bool("eval.single_view", false, "drop the fused state every frame (the paper's single-view 'S' rows)");
  d.Int("eval.state_reset_every", 0,
        "restart the fused state every N frames of a sequence (0 = never: the recurrent state of the paper); "
        "shows whether a state fused over many frames drifts from what training clips showed the model",
        0, kBig);
  d.Choice("eval.output", "refined",
           "which depth of the model is scored and written: refined (the final output) or coarse (the regression D_t "
           "before refinement, to see what each stage contributes)",
           {"refined", "coarse"});
  d.Strs("eval.baselines", {}, "reference baselines evaluated beside the model: nearest | ip_basic");
  d.Real("eval.max_pose_jump_m", 1.0, "a frame whose camera moved more than this from the previous one runs single-view, metres", 0.0, kBig);
  // 3D reconstruction metrics (needs a build with Open3D): TSDF fusion of the completed and of the GT depth.
  d.Bool("eval.reconstruction.enabled", false,
         "fuse each sequence's completed depth and its GT depth (frames with a valid pose only) into TSDF meshes and "
         "report accuracy / completeness / chamfer / precision / recall / F-score (needs a build with Open3D)");
  d.Real("eval.reconstruction.voxel_size_m", 0.04, "TSDF voxel size, metres", 1e-3, 10.0);
  d.Real("eval.reconstruction.truncation_m", 0.12, "TSDF truncation distance, metres (at least the voxel size)", 1e-3, 100.0);
  d.Real("eval.reconstruction.max_depth_m", 3.0, "depths beyond this are not integrated (pred and GT alike), metres", 1e-3, 1e6);
  d.Real("eval.reconstruction.fscore_threshold_m", 0.05, "distance threshold of precision / recall / F-score, metres (paper: 5 cm)", 1e-4, 10.0);
  d.Real("eval.reconstruction.downsample_m", 0.02,
         "mesh vertices are thinned on a voxel grid of this size before the comparison, metres (NeuralRecon: 2 cm; 0 = none)", 0.0, 10.0);
  d.Bool("eval.reconstruction.mask_pred_to_gt", false,
         "integrate the completed depth only where the frame's GT depth is valid (surfaces GT never saw then do not "
         "lower precision); false = the whole completed depth map, as a user would fuse it");
  d.Bool("eval.reconstruction.save_meshes", true, "write OUTPUT/meshes/<sequence>_pred.ply and <sequence>_gt.ply");
}

void DeclareInfer(Declarer& d) {
  d.Real("infer.depth_png_scale", 256.0, "written depth png value per metre (KITTI convention: 256)", 1e-6, 65535.0);
  d.Choice("infer.color_range", "percentile", "depth colourisation range: fixed (color_min_m..color_max_m) or percentile",
           {"fixed", "percentile"});
  d.Real("infer.color_min_m", 0.0, "fixed colour range: depth shown as the first colour, metres", 0.0, 1e6);
  d.Real("infer.color_max_m", 10.0, "fixed colour range: depth shown as the last colour, metres", 1e-6, 1e6);
  d.Real("infer.color_percentile_low", 2.0, "percentile colour range: low percentile", 0.0, 100.0);
  d.Real("infer.color_percentile_high", 98.0, "percentile colour range: high percentile", 0.0, 100.0);
  d.Bool("infer.write_ply", false, "write a coloured .ply point cloud per frame");
  d.Int("infer.ply_stride", 2, "keep every n-th pixel in each direction in the .ply (pixels)", 1, 1000);
}

}  // namespace

const std::map<std::string, std::string>& RenamedConfigKeys() {
  // 2026-12-15: the TSDF metrics became eval.reconstruction.*, the Gloo options train.distributed.*.
  static const std::map<std::string, std::string> renamed = {
      {"eval.tsdf.enabled", "eval.reconstruction.enabled"},
      {"eval.tsdf.voxel_size_m", "eval.reconstruction.voxel_size_m"},
      {"eval.tsdf.truncation_m", "eval.reconstruction.truncation_m"},
      {"eval.tsdf.fscore_threshold_m", "eval.reconstruction.fscore_threshold_m"},
      {"train.dist.timeout_s", "train.distributed.timeout_s"},
  };
  return renamed;
}

const std::map<std::string, ConfigValue>& ValuesBeforeConfigKeysExisted() {
  // 2026-12-17: the gated cross-attention with the same-plane path became the default; checkpoints written
  // before model.fusion.gated existed have the post-norm cross-attention without that path.
  static const std::map<std::string, ConfigValue> before = {
      {"model.fusion.gated", false},
      {"model.fusion.previous_residual", false},
  };
  return before;
}

Config Config::Defaults() {
  Config cfg;
  Declarer d{cfg};
  DeclareSystem(d);
  DeclareData(d);
  DeclareSynthetic(d);
  DeclareModel(d);
  DeclareTrain(d);
  DeclareEval(d);
  DeclareInfer(d);
  return cfg;
}

}  // namespace rayfusion
