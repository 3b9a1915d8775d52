rayfusion_add_library(rayfusion_cli
  SRCS command.cc info_command.cc info_extensions.cc generate_command.cc data_command.cc train_command.cc eval_command.cc report_command.cc infer_command.cc
       export_command.cc bench_command.cc
  DEPS rayfusion_core rayfusion_config rayfusion_train nlohmann_json::nlohmann_json
  PRIVATE_DEPS rayfusion_bench rayfusion_geometry rayfusion_data rayfusion_models rayfusion_eval rayfusion_tsdf ${TORCH_LIBRARIES}
               spdlog::spdlog)
if(TARGET CLI11::CLI11)
  target_link_libraries(rayfusion_cli PUBLIC CLI11::CLI11)  # command.h includes <CLI/CLI.hpp>
endif()
