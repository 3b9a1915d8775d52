# End to end: the sub-commands in-process (support/cli_testing.h) and, for training, the real binary.
rayfusion_add_test(cli_test SRCS cli_test.cc DEPS rayfusion_cli)
rayfusion_add_test(cli_data_command_test SRCS data_command_test.cc DEPS rayfusion_cli)
rayfusion_add_test(cli_infer_command_test SRCS infer_command_test.cc DEPS rayfusion_cli)
rayfusion_add_test(cli_eval_command_test SRCS eval_command_test.cc DEPS rayfusion_cli)
rayfusion_add_test(cli_export_command_test SRCS export_command_test.cc DEPS rayfusion_cli)
rayfusion_add_test(cli_train_command_test SRCS train_command_test.cc DEPS rayfusion_cli)
# It runs the real binary as separate processes.
if(TARGET cli_train_command_test)
  add_dependencies(cli_train_command_test rayfusion_bin)
endif()
