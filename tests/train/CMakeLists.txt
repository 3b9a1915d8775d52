rayfusion_add_tests(PREFIX train_ DEPS rayfusion_train
  TESTS losses_test checkpoint_test trainer_test distributed_test step_diagnostics_test weight_average_test
        checkpoint_model_test clip_step_test)
rayfusion_add_test(train_loop_test SRCS train_loop_test.cc DEPS rayfusion_train)
