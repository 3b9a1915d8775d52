# The fuzz harness (issue 14): every on-disk format the readers take, the checkpoint loader and the config
# parser under deterministic mutations, in-process and (for a sample) through the `rayfusion` binary.
rayfusion_add_test(fuzz_test
  SRCS fuzz_harness.cc fuzz_datasets.cc reader_fuzz_test.cc checkpoint_fuzz_test.cc config_fuzz_test.cc
       size_bounds_test.cc
  DEPS rayfusion_cli rayfusion_data rayfusion_eval spdlog::spdlog ${OpenCV_LIBS})
if(TARGET fuzz_test)
  add_dependencies(fuzz_test rayfusion_bin)  # the child-process cases run the real binary
endif()
