# The benchmarks (`rayfusion bench`, scripts/bench.sh): the model's per-frame forward, the training step, the
# per-op profile they share, sgemm and attention memory. Each starts from the whole config tree
# (config/config_tree.h), as every run does.
rayfusion_add_library(rayfusion_bench
  SRCS model_benchmark.cc op_profile.cc train_step_benchmark.cc
  DEPS rayfusion_core ${TORCH_LIBRARIES} nlohmann_json::nlohmann_json
  PRIVATE_DEPS rayfusion_config rayfusion_geometry rayfusion_models rayfusion_train)
