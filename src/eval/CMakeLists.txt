# Evaluation: metrics, reference baselines, the sequence evaluator (and inference, export, visualisation).
# rayfusion_tsdf (below) for the reconstruction block of the metrics record and `rayfusion eval`'s meshes.
rayfusion_add_library(rayfusion_eval
  SRCS depth_metrics.cc interpolation_baselines.cc sequence_evaluator.cc depth_visualization.cc npy_file.cc
       eval_images.cc report.cc depth_video.cc metrics_record.cc evaluation_run.cc inference_run.cc eval_options.cc
       sequence_stepper.cc
  # opencv_videoio: cv::VideoWriter in depth_video.h, for `rayfusion infer --video` (the top level finds core,
  # imgproc and imgcodecs only; the imported target of every installed OpenCV module is defined by that same
  # find_package).
  DEPS rayfusion_core rayfusion_geometry rayfusion_data rayfusion_models rayfusion_tsdf ${TORCH_LIBRARIES}
       nlohmann_json::nlohmann_json opencv_core opencv_videoio
  PRIVATE_DEPS opencv_imgproc opencv_imgcodecs spdlog::spdlog)
# The report finds scripts/plot_report.py in the source tree it was configured from (eval/source_dir.h), a
# generated header rather than a -D so that the shared precompiled header stays valid for this target.
configure_file(source_dir.h.in ${CMAKE_CURRENT_BINARY_DIR}/generated/eval/source_dir.h @ONLY)
target_include_directories(rayfusion_eval PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)

# TSDF reconstruction metrics: a small target of its own, compiled without the torch precompiled header so
# that Open3D's Eigen / fmt headers never meet <torch/torch.h>; Open3D stays a private dependency (its
# include paths and definitions do not reach the users of tsdf_reconstruction.h).
add_library(rayfusion_tsdf STATIC tsdf_reconstruction.cc)
target_include_directories(rayfusion_tsdf PUBLIC ${PROJECT_SOURCE_DIR}/src)
target_link_libraries(rayfusion_tsdf PUBLIC rayfusion_geometry opencv_core PRIVATE rayfusion_core)
target_compile_options(rayfusion_tsdf PRIVATE ${RAYFUSION_WARNING_FLAGS} ${RAYFUSION_CODE_FLAGS})
if(RAYFUSION_HAVE_OPEN3D)
  target_link_libraries(rayfusion_tsdf PRIVATE Open3D::Open3D)
  target_compile_definitions(rayfusion_tsdf PRIVATE RAYFUSION_HAVE_OPEN3D)
endif()
