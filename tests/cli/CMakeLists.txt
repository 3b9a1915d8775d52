# End to end: the sub-commands in-process (support/cli_testing.h) and, for training, the real binary.
rayfusion_add_test(cli_test SRCS cli_test.cc DEPS rayfusion_cli rayfusion_models)  # models: FusedConvAvailable
rayfusion_add_tests(PREFIX cli_ DEPS rayfusion_cli
  TESTS data_command_test infer_command_test eval_command_test export_command_test train_command_test)
# It runs the real binary as separate processes.
if(TARGET cli_train_command_test)
  add_dependencies(cli_train_command_test rayfusion_bin)
endif()
