# The whole tree of defaults: each struct read back from it, its keys, docs and ranges, files and overrides.
rayfusion_add_test(config_tree_test SRCS config_tree_test.cc
                   DEPS rayfusion_config rayfusion_data rayfusion_models rayfusion_eval rayfusion_train_options)
