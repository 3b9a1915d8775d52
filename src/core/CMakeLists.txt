rayfusion_add_library(rayfusion_core
  SRCS atomic_file.cc crc32.cc config.cc option_binder.cc renamed_config_keys.cc cpu_allocator.cc file_util.cc subprocess.cc
       system_info.cc
  # The headers include no third-party header (config.h hides yaml-cpp behind void*).
  PRIVATE_DEPS ${TORCH_LIBRARIES} yaml-cpp spdlog::spdlog nlohmann_json::nlohmann_json Threads::Threads)
target_compile_definitions(rayfusion_core PRIVATE
  RAYFUSION_VERSION="${PROJECT_VERSION}" RAYFUSION_BUILD_TYPE="${CMAKE_BUILD_TYPE}")
if(RAYFUSION_WITH_DISTRIBUTED)
  target_compile_definitions(rayfusion_core PRIVATE RAYFUSION_WITH_DISTRIBUTED)
endif()

