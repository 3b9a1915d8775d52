rayfusion_add_library(rayfusion_cli
  SRCS command.cc info_command.cc info_extensions.cc generate_command.cc data_command.cc train_command.cc eval_command.cc report_command.cc infer_command.cc
       export_command.cc bench_command.cc
  DEPS rayfusion_geometry rayfusion_data rayfusion_train rayfusion_models rayfusion_tsdf)
if(TARGET CLI11::CLI11)
  target_link_libraries(rayfusion_cli PUBLIC CLI11::CLI11)
endif()

rayfusion_add_test(cli_test SRCS cli_test.cc DEPS rayfusion_cli)
rayfusion_add_test(cli_data_command_test SRCS data_command_test.cc DEPS rayfusion_cli)
rayfusion_add_test(cli_infer_command_test SRCS infer_command_test.cc DEPS rayfusion_cli)
rayfusion_add_test(cli_eval_command_test SRCS eval_command_test.cc DEPS rayfusion_cli)
rayfusion_add_test(cli_export_command_test SRCS export_command_test.cc DEPS rayfusion_cli)
rayfusion_add_test(cli_train_command_test SRCS train_command_test.cc DEPS rayfusion_cli)
# It runs the real binary as separate processes.
if(TARGET cli_train_command_test)
  add_dependencies(cli_train_command_test rayfusion)
endif()
