rayfusion_add_library(rayfusion_core
  SRCS atomic_file.cc config.cc config_defaults.cc cpu_allocator.cc file_util.cc subprocess.cc system_info.cc
  DEPS ${TORCH_LIBRARIES} yaml-cpp spdlog::spdlog nlohmann_json::nlohmann_json ${OpenCV_LIBS} Threads::Threads)
target_compile_definitions(rayfusion_core PRIVATE
  RAYFUSION_VERSION="${PROJECT_VERSION}" RAYFUSION_BUILD_TYPE="${CMAKE_BUILD_TYPE}")
if(RAYFUSION_WITH_DISTRIBUTED)
  target_compile_definitions(rayfusion_core PRIVATE RAYFUSION_WITH_DISTRIBUTED)
endif()

if(RAYFUSION_BUILD_TESTS)
  # Helpers for tests: temporary folders, the path of ../shared/data, skipping when it is absent.
  rayfusion_add_library(rayfusion_testing SRCS testing.cc DEPS rayfusion_core GTest::gtest)
endif()

rayfusion_add_test(core_config_test SRCS config_test.cc DEPS rayfusion_core)
rayfusion_add_test(core_atomic_file_test SRCS atomic_file_test.cc DEPS rayfusion_core)
rayfusion_add_test(core_file_util_test SRCS file_util_test.cc DEPS rayfusion_core)
rayfusion_add_test(core_cpu_allocator_test SRCS cpu_allocator_test.cc DEPS rayfusion_core)
