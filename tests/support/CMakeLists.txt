# Helpers for tests, linked into every test by rayfusion_add_test: temporary folders, the path of
# ../shared/data, skipping when it is absent (testing.h), and header-only helpers included as
# "support/<name>.h" (tests/ is their include root): the in-process CLI runner (cli_testing.h), files in the
# readers' exact formats (reader_test_util.h, rgbd_benchmark_test_util.h), the generator's files read back
# (pipeline_test_dataset.h), the tiny checkpoint module, the reference attention, the kernel ops' path
# runner (kernel_paths_test_util.h) and the NLSPN module's output and gradients (nlspn_test_util.h). Not part
# of any library.
# The headers include gtest, OpenCV (images in the datasets' formats) and torch (the tiny modules).
rayfusion_add_library(rayfusion_testing SRCS testing.cc DEPS GTest::gtest ${OpenCV_LIBS} ${TORCH_LIBRARIES}
  PRIVATE_DEPS rayfusion_core)
target_include_directories(rayfusion_testing PUBLIC ${PROJECT_SOURCE_DIR}/tests)
