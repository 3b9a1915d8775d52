# Evaluation: metrics, reference baselines, the sequence evaluator (and inference, export, visualisation).
rayfusion_add_library(rayfusion_eval
  SRCS depth_metrics.cc interpolation_baselines.cc sequence_evaluator.cc depth_visualization.cc report_figures.cc
  DEPS rayfusion_data rayfusion_models)

rayfusion_add_test(eval_depth_metrics_test SRCS depth_metrics_test.cc DEPS rayfusion_eval)
rayfusion_add_test(eval_interpolation_baselines_test SRCS interpolation_baselines_test.cc DEPS rayfusion_eval)
rayfusion_add_test(eval_depth_visualization_test SRCS depth_visualization_test.cc DEPS rayfusion_eval)
