# The config tests read the project's tree (config/config_tree.h), so they link the config library; the
# binder's own tests need core alone.
rayfusion_add_test(core_config_test SRCS config_test.cc DEPS rayfusion_core rayfusion_config)
rayfusion_add_tests(PREFIX core_ DEPS rayfusion_core
  TESTS option_binder_test atomic_file_test file_util_test cpu_allocator_test system_info_test crc32_test)
