# Tests that read the config tree (train/config_tree.h) link the train library.
rayfusion_add_test(eval_depth_metrics_test SRCS depth_metrics_test.cc DEPS rayfusion_eval rayfusion_train)
rayfusion_add_test(eval_interpolation_baselines_test SRCS interpolation_baselines_test.cc DEPS rayfusion_eval)
rayfusion_add_test(eval_depth_visualization_test SRCS depth_visualization_test.cc DEPS rayfusion_eval)
rayfusion_add_test(eval_report_test SRCS report_test.cc DEPS rayfusion_eval)
rayfusion_add_test(eval_depth_video_test SRCS depth_video_test.cc DEPS rayfusion_eval)
rayfusion_add_test(eval_sequence_evaluator_test SRCS sequence_evaluator_test.cc DEPS rayfusion_eval rayfusion_models rayfusion_data
                   rayfusion_train)
rayfusion_add_test(eval_metrics_record_test SRCS metrics_record_test.cc DEPS rayfusion_eval)
rayfusion_add_test(eval_evaluation_run_test SRCS evaluation_run_test.cc DEPS rayfusion_eval rayfusion_train)
rayfusion_add_test(eval_inference_run_test SRCS inference_run_test.cc DEPS rayfusion_eval rayfusion_train)
rayfusion_add_test(eval_tsdf_reconstruction_test SRCS tsdf_reconstruction_test.cc DEPS rayfusion_tsdf)
