# The model layer: the RayFusion network stage by stage and its variants (model_registry.cc); the
# benchmarks are in src/bench.
rayfusion_add_library(rayfusion_models
  SRCS batch_norm.cc conv_batch_norm.cc volume_layout.cc pseudo3d_conv.cc rgbd_encoder.cc unet3d.cc cost_volume_builder.cc
       volume_alignment.cc ray_attention.cc kernels/kernel_path.cc kernels/attention.cc kernels/attention_vector.cc kernels/trilinear_sampling.cc kernels/nlspn_affinities.cc kernels/nlspn_propagation.cc kernels/batch_norm_activation.cc kernels/volume_ops.cc kernels/add_layer_norm.cc kernels/plane_softmax.cc kernels/sparse_volume.cc compute_precision.cc fused_conv.cc ray_fusion_stage.cc conv_gru_fusion.cc depth_regression.cc nlspn.cc sample_accumulation.cc nearest_fill_gate.cc
       rayfusion_model.cc model_registry.cc torchscript_export.cc
  DEPS rayfusion_core rayfusion_geometry ${TORCH_LIBRARIES} nlohmann_json::nlohmann_json
  PRIVATE_DEPS spdlog::spdlog)
if(RAYFUSION_HAVE_ONEDNN)
  # On the one file that calls oneDNN: the other sources keep the precompiled header's exact flags.
  set_source_files_properties(fused_conv.cc PROPERTIES COMPILE_DEFINITIONS RAYFUSION_HAVE_ONEDNN=1
                              INCLUDE_DIRECTORIES "${ONEDNN_INCLUDE_DIR}")
  target_link_libraries(rayfusion_models PRIVATE ${ONEDNN_LIBRARY})
endif()
