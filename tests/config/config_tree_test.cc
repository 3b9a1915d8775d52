#include "config/config_tree.h"

#include <gtest/gtest.h>

#include "core/option_binder.h"
#include "core/renamed_config_keys.h"
#include "core/system_info.h"
#include "data/clip_dataset.h"
#include "data/data_options.h"
#include "data/prefetch_loader.h"
#include "data/sparse_sampler.h"
#include "data/synthetic_generator.h"
#include "eval/depth_visualization.h"
#include "eval/evaluation_run.h"
#include "eval/sequence_evaluator.h"
#include "models/model_registry.h"
#include "models/rayfusion_model.h"
#include "train/train_options.h"

namespace rayfusion {
namespace {

// The struct read from the tree of defaults is the default-constructed struct: its initialisers are the
// defaults, and nothing is lost on the way.
TEST(ConfigTree, EachStructReadFromTheDefaultsIsItsDefaultConstructedSelf) {
  const Config tree = DefaultConfig();
#define EXPECT_DEFAULT(Struct, ...)                                            \
  do {                                                                         \
    const Struct read = ReadOptions<Struct>(tree), made{};                     \
    for (const auto& [name, same] : std::vector<std::pair<const char*, bool>>{__VA_ARGS__}) \
      EXPECT_TRUE(same) << #Struct "." << name;                               \
  } while (0)
#define F(field) std::pair<const char*, bool>{#field, read.field == made.field}
  EXPECT_DEFAULT(SystemOptions, F(threads), F(device), F(seed), F(cpu_allocator), F(caching_allocator.slack_mib),
                 F(log_level));
  EXPECT_DEFAULT(DataOptions, F(name), F(root), F(train_split), F(val_split), F(test_split), F(train_frames),
                 F(val_frames), F(test_frames), F(frame_step), F(max_frames_per_sequence), F(max_sequences),
                 F(bad_frame_policy));
  EXPECT_DEFAULT(ClipOptions, F(length), F(stride), F(crop_height_px), F(crop_width_px), F(hflip), F(color_jitter),
                 F(fused_sparse_drop), F(fused_sparse_keep), F(crop_bottom), F(sparse_density_min),
                 F(sparse_density_prob));
  EXPECT_DEFAULT(SparseSamplerOptions, F(policy), F(num_points), F(density_percent), F(num_lines),
                 F(line_keep_fraction), F(keypoint_min_distance_px), F(keypoint_quality));
  EXPECT_DEFAULT(EvalSparseOptions, F(policy), F(num_points), F(density_percent), F(keep_share));
  EXPECT_DEFAULT(PrefetchLoaderOptions, F(num_workers), F(prefetch_batches), F(batch_size), F(seed));
  EXPECT_DEFAULT(SyntheticOptions, F(num_train_sequences), F(num_val_sequences), F(num_test_sequences),
                 F(Fingerprint()));
  EXPECT_DEFAULT(ModelBuildOptions, F(name), F(cpu_training_kernels), F(precision));
  EXPECT_DEFAULT(RayFusionModelOptions, F(depth_min_m), F(depth_max_m), F(num_planes), F(pad_mode),
                 F(cost_volume.encoder_channels), F(cost_volume.image_feature_channels), F(cost_volume.unet_channels),
                 F(cost_volume.out_channels), F(cost_volume.sparse_downsample), F(cost_volume.encoder_blocks),
                 F(cost_volume.encoder_depth_input), F(cost_volume.plane_depth_channel), F(ray_fusion.channels),
                 F(ray_fusion.heads), F(ray_fusion.ffn_channels), F(ray_fusion.conv_layers), F(ray_fusion.dropout),
                 F(ray_fusion.previous_residual), F(ray_fusion.gated), F(spn.iterations), F(spn.channels),
                 F(spn.gamma_init), F(spn.reset_sparse), F(spn.guidance), F(spn.confidence),
                 F(spn.support_window_px));
  EXPECT_DEFAULT(EvaluationOptions, F(metric.depth_min_m), F(metric.depth_max_m), F(metric.distance_bands_m),
                 F(max_frames_per_sequence),
                 F(single_view), F(state_reset_every), F(coarse_output), F(max_pose_jump_m), F(seed), F(baselines));
  EXPECT_DEFAULT(ReconstructionOptions, F(enabled), F(save_meshes), F(tsdf.voxel_size_m), F(tsdf.truncation_m),
                 F(tsdf.max_depth_m), F(tsdf.fscore_threshold_m), F(tsdf.downsample_m), F(tsdf.mask_pred_to_gt));
  EXPECT_DEFAULT(VisualizationOptions, F(depth_png_scale), F(color_range), F(color_min_m), F(color_max_m),
                 F(percentile_low), F(percentile_high), F(write_ply), F(ply_stride));
  EXPECT_DEFAULT(TrainerOptions, F(epochs), F(max_steps), F(max_time_s), F(weight_decay), F(schedule.kind),
                 F(schedule.base_lr), F(schedule.milestones_epochs), F(schedule.gamma), F(schedule.min_factor),
                 F(schedule.decay_start), F(schedule.warmup_steps), F(clip_step.detach_state), F(clip_step.recompute),
                 F(grad_clip_norm), F(ema_decay), F(log_every_steps), F(val_every_steps), F(val_max_frames),
                 F(checkpoint_every_steps));
  EXPECT_DEFAULT(LossWeights, F(l1), F(ce), F(spn_l1));
  EXPECT_DEFAULT(DistributedOptions, F(timeout_s), F(main_wait_s), F(sync_batchnorm));
  EXPECT_DEFAULT(CheckpointLoadOptions, F(weights));
#undef F
#undef EXPECT_DEFAULT
  // eval.units is "auto" in the tree and resolved when read (data.name scannet: metres).
  EXPECT_EQ(MetricOptions{}.units, "auto");
  EXPECT_EQ(ReadOptions<MetricOptions>(tree).units, "m");
}

TEST(ConfigTree, HoldsEveryKeyWithItsDefaultDocAndRange) {
  const Config tree = DefaultConfig();
  EXPECT_EQ(tree.Entries().size(), 157u);
  for (const auto& [key, e] : tree.Entries()) EXPECT_FALSE(e.doc.empty()) << key;

  const ConfigEntry& planes = tree.Entry("model.num_planes");
  EXPECT_EQ(planes.value, ConfigValue(int64_t{16}));
  EXPECT_EQ(planes.doc, "D, depth hypothesis planes (paper: 16)");
  EXPECT_EQ(planes.min_value, 2.0);
  EXPECT_EQ(planes.max_value, 512.0);
  EXPECT_EQ(tree.Entry("system.seed").max_value, 4294967295.0);
  EXPECT_EQ(tree.Entry("data.max_sequences").max_value, kUnbounded);
  EXPECT_EQ(tree.GetIntList("train.lr_milestones"), (std::vector<int64_t>{10, 15, 20, 25}));
  EXPECT_DOUBLE_EQ(tree.GetDouble("train.ema_decay"), 0.995);
  EXPECT_EQ(tree.GetInt("model.spn.channels"), 52);
  EXPECT_DOUBLE_EQ(tree.GetDouble("eval.depth_max_m"), 10.0);
  EXPECT_EQ(tree.GetString("eval.units"), "auto");
  EXPECT_EQ(tree.Entry("eval.units").choices, (std::vector<std::string>{"auto", "mm", "m"}));
  EXPECT_EQ(tree.GetString("eval.output"), "refined");
  EXPECT_EQ(tree.Entry("eval.output").choices, (std::vector<std::string>{"refined", "coarse"}));
  EXPECT_EQ(tree.GetString("data.sparse.policy"), "random_points");
  EXPECT_EQ(tree.Entry("data.sparse.policy").choices,
            (std::vector<std::string>{"dataset", "random_points", "density", "scanlines", "keypoints"}));
  EXPECT_EQ(tree.GetString("train.recompute"), "none");
  EXPECT_EQ(tree.GetStringList("data.kitti.cameras"), (std::vector<std::string>{"image_02", "image_03"}));
  EXPECT_TRUE(tree.GetStringList("eval.baselines").empty());
  EXPECT_EQ(tree.GetString("data.tum.k_file"), "");
  EXPECT_TRUE(tree.GetBool("model.fusion.gated"));
  // Keys more than one struct reads have the owner's doc (a second binding carries none).
  EXPECT_EQ(tree.Entry("model.cost_volume.out_channels").doc,
            "C, channels of the cost volume (fusion works on C-channel tokens)");
  EXPECT_EQ(tree.Entry("system.seed").doc, "seed for every random choice (sparse sampling, augmentation, init)");
  for (const auto& [key, value] : ValuesBeforeConfigKeysExisted()) EXPECT_TRUE(tree.Has(key)) << key;
}

TEST(ConfigTree, LoadConfigAppliesTheFileThenTheOverrides) {
  const Config cfg = LoadConfig("", {"model.num_planes=8", "train.lr=0.01"});
  EXPECT_EQ(ReadOptions<RayFusionModelOptions>(cfg).num_planes, 8);
  EXPECT_EQ(ReadOptions<DepthPlaneOptions>(cfg).num_planes, 8);
  EXPECT_DOUBLE_EQ(ReadOptions<TrainerOptions>(cfg).schedule.base_lr, 0.01);
  EXPECT_EQ(cfg.Entry("model.num_planes").source, "command line");
  // Each layer's declarations alone are a consistent part of the tree.
  Config models;
  OptionBinder b(&models);
  DeclareOptions<SystemOptions>(b);
  DeclareModelOptions(b);
  const Config full = DefaultConfig();
  for (const auto& [key, e] : models.Entries()) {
    EXPECT_EQ(e.value, full.Entry(key).value) << key;
    EXPECT_EQ(e.doc, full.Entry(key).doc) << key;
  }
}

}  // namespace
}  // namespace rayfusion
