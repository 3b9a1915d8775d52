# The config tests read the project's tree (train/config_tree.h), so they link the train library; the binder's
# own tests need core alone.
rayfusion_add_test(core_config_test SRCS config_test.cc DEPS rayfusion_core rayfusion_train)
rayfusion_add_test(core_option_binder_test SRCS option_binder_test.cc DEPS rayfusion_core)
rayfusion_add_test(core_atomic_file_test SRCS atomic_file_test.cc DEPS rayfusion_core)
rayfusion_add_test(core_file_util_test SRCS file_util_test.cc DEPS rayfusion_core)
rayfusion_add_test(core_cpu_allocator_test SRCS cpu_allocator_test.cc DEPS rayfusion_core)
rayfusion_add_test(core_system_info_test SRCS system_info_test.cc DEPS rayfusion_core)
rayfusion_add_test(core_crc32_test SRCS crc32_test.cc DEPS rayfusion_core)
