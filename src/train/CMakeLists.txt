# Training: losses, the learning-rate schedule, checkpoints and the trainer. Their options structs
# (train_options.h) are a library of their own on core alone, which the config tree (src/config/) declares
# below this one.
rayfusion_add_library(rayfusion_train_options
  SRCS train_options.cc
  DEPS rayfusion_core)

rayfusion_add_library(rayfusion_train
  SRCS losses.cc lr_schedule.cc checkpoint.cc distributed.cc launcher.cc step_diagnostics.cc trainer.cc
       train_loop.cc hooks.cc
       weight_average.cc clip_step.cc cpu_rng_state.cc checkpoint_model.cc
  DEPS rayfusion_core rayfusion_train_options rayfusion_geometry rayfusion_models rayfusion_eval ${TORCH_LIBRARIES}
       nlohmann_json::nlohmann_json
  PRIVATE_DEPS rayfusion_config rayfusion_data spdlog::spdlog)
if(RAYFUSION_WITH_DISTRIBUTED)
  # distributed.cc compiles the c10d Gloo process group (libtorch ships it; libgloo-dev gives the headers).
  target_compile_definitions(rayfusion_train PRIVATE RAYFUSION_WITH_DISTRIBUTED)
  target_include_directories(rayfusion_train PRIVATE ${GLOO_INCLUDE_DIR})
endif()
