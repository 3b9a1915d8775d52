rayfusion_add_test(models_test
  SRCS conv_batch_norm_test.cc cost_volume_builder_test.cc volume_alignment_test.cc ray_fusion_stage_test.cc compute_precision_test.cc fused_conv_test.cc volume_layout_test.cc
       depth_regression_test.cc sample_accumulation_test.cc nearest_fill_gate_test.cc
       nlspn_test.cc rayfusion_model_test.cc
  DEPS rayfusion_models rayfusion_config)  # the config tree (config/config_tree.h)

# The kernel ops (src/models/kernels/), one file per family: each on its vector, scalar and torch-op path.
rayfusion_add_test(models_kernels_test
  SRCS kernels/kernel_path_test.cc kernels/attention_test.cc kernels/trilinear_sampling_test.cc kernels/nlspn_test.cc
       kernels/batch_norm_activation_test.cc kernels/volume_ops_test.cc
       kernels/add_layer_norm_test.cc kernels/plane_softmax_test.cc kernels/sparse_volume_test.cc
  DEPS rayfusion_models)

# TorchScript export of the step (the C++ tracer) and the loaded file as a DepthVideoModel.
rayfusion_add_test(models_torchscript_test SRCS torchscript_export_test.cc DEPS rayfusion_models rayfusion_config)
rayfusion_add_test(models_batch_norm_test SRCS batch_norm_test.cc DEPS rayfusion_models)
# The alignment on generated frames as the dataset readers return them (pose and K conventions end to end).
rayfusion_add_test(models_alignment_data_test SRCS volume_alignment_data_test.cc DEPS rayfusion_models rayfusion_data
                   rayfusion_config)
