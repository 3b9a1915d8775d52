# The config tree (config_tree.h): the whole tree of defaults, assembled from the option lists of the layers
# below (data, models, eval, and train's options, train/train_options.h), so that the train library, the
# benchmarks and the CLI load runs through it and lower-layer tests link it without the trainer.
rayfusion_add_library(rayfusion_config
  SRCS config_tree.cc
  DEPS rayfusion_core
  PRIVATE_DEPS rayfusion_data rayfusion_models rayfusion_eval rayfusion_train_options)
