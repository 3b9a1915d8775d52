# Evaluation: metrics, reference baselines, the sequence evaluator (and inference, export, visualisation).
rayfusion_add_library(rayfusion_eval
  SRCS depth_metrics.cc interpolation_baselines.cc sequence_evaluator.cc depth_visualization.cc report_figures.cc
  DEPS rayfusion_data rayfusion_models)

rayfusion_add_test(eval_depth_metrics_test SRCS depth_metrics_test.cc DEPS rayfusion_eval)
rayfusion_add_test(eval_interpolation_baselines_test SRCS interpolation_baselines_test.cc DEPS rayfusion_eval)
rayfusion_add_test(eval_depth_visualization_test SRCS depth_visualization_test.cc DEPS rayfusion_eval)

# TSDF reconstruction metrics: a small target of its own, compiled without the torch precompiled header so
# that Open3D's Eigen / fmt headers never meet <torch/torch.h>; Open3D stays a private dependency (its
# include paths and definitions do not reach the users of tsdf_reconstruction.h).
add_library(rayfusion_tsdf STATIC tsdf_reconstruction.cc)
target_include_directories(rayfusion_tsdf PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(rayfusion_tsdf PUBLIC rayfusion_geometry ${OpenCV_LIBS})
target_compile_options(rayfusion_tsdf PRIVATE ${RAYFUSION_WARNING_FLAGS})
if(RAYFUSION_HAVE_OPEN3D)
  target_link_libraries(rayfusion_tsdf PRIVATE Open3D::Open3D)
  target_compile_definitions(rayfusion_tsdf PRIVATE RAYFUSION_HAVE_OPEN3D)
endif()
rayfusion_add_test(eval_tsdf_reconstruction_test SRCS tsdf_reconstruction_test.cc DEPS rayfusion_tsdf)
