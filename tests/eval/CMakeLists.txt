rayfusion_add_tests(PREFIX eval_ DEPS rayfusion_eval
  TESTS interpolation_baselines_test depth_visualization_test report_test depth_video_test metrics_record_test)
# Tests that read the config tree (config/config_tree.h) link the config library.
rayfusion_add_tests(PREFIX eval_ DEPS rayfusion_eval rayfusion_config
  TESTS depth_metrics_test evaluation_run_test inference_run_test)
rayfusion_add_test(eval_sequence_evaluator_test SRCS sequence_evaluator_test.cc DEPS rayfusion_eval rayfusion_models rayfusion_data
                   rayfusion_config)
rayfusion_add_test(eval_tsdf_reconstruction_test SRCS tsdf_reconstruction_test.cc DEPS rayfusion_tsdf)
