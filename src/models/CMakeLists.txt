# The model layer: the RayFusion network stage by stage, its variants (model_registry.cc) and the
# model benchmark.
rayfusion_add_library(rayfusion_models
  SRCS batch_norm.cc conv_batch_norm.cc volume_layout.cc pseudo3d_conv.cc rgbd_encoder.cc unet3d.cc cost_volume_builder.cc
       volume_alignment.cc ray_attention.cc cpu_kernels.cc kernel_autograd.cc compute_precision.cc ray_fusion.cc conv_gru_fusion.cc depth_regression.cc nlspn.cc
       rayfusion_model.cc model_registry.cc model_benchmark.cc op_profile.cc torchscript_export.cc
  DEPS rayfusion_geometry)

rayfusion_add_test(models_test
  SRCS conv_batch_norm_test.cc cost_volume_builder_test.cc volume_alignment_test.cc ray_fusion_test.cc cpu_kernels_test.cc kernel_autograd_test.cc compute_precision_test.cc volume_layout_test.cc op_profile_test.cc
       depth_regression_test.cc
       nlspn_test.cc rayfusion_model_test.cc
  DEPS rayfusion_models)

# TorchScript export of the step (the C++ tracer) and the loaded file as a DepthVideoModel.
rayfusion_add_test(models_torchscript_test SRCS torchscript_export_test.cc DEPS rayfusion_models)
rayfusion_add_test(models_batch_norm_test SRCS batch_norm_test.cc DEPS rayfusion_models)
# The alignment on generated frames as the dataset readers return them (pose and K conventions end to end).
rayfusion_add_test(models_alignment_data_test SRCS volume_alignment_data_test.cc DEPS rayfusion_models rayfusion_data)
