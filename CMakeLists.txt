cmake_minimum_required(VERSION 3.18)
project(RayFusion VERSION 0.1.0 LANGUAGES CXX)

# RayFusion C++: sparse depth video completion (ECCV 2024 RayFusion) on LibTorch.
# Build against Debian's libtorch-dev by default; pass -DTorch_DIR=/path/to/libtorch/share/cmake/Torch
# (or CMAKE_PREFIX_PATH) to build against another distribution, e.g. an official CUDA build.

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(RAYFUSION_BUILD_TESTS "Build the GoogleTest suites and register them with ctest" ON)
option(RAYFUSION_USE_CCACHE "Use ccache when it is installed" ON)
option(RAYFUSION_WITH_DISTRIBUTED "Build Gloo-based distributed data-parallel training (needs libgloo-dev)" ON)
set(RAYFUSION_WITH_OPEN3D AUTO CACHE STRING "Open3D for TSDF 3D reconstruction metrics: AUTO (use if found) | ON (required) | OFF")
set_property(CACHE RAYFUSION_WITH_OPEN3D PROPERTY STRINGS AUTO ON OFF)

include(GNUInstallDirs)
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")
include(RayFusionHelpers)
rayfusion_setup_ccache()

find_package(Torch REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 CONFIG QUIET)
find_package(Threads REQUIRED)
# Every target compiles with OpenMP: at::parallel_for is header code that runs serially unless the calling
# translation unit is built with -fopenmp, so without it our own kernels ran on one core.
find_package(OpenMP REQUIRED COMPONENTS CXX)

# Gloo: LibTorch ships the library (c10d's Gloo process group is inside libtorch_cpu); libgloo-dev gives the
# headers, found wherever they are installed (or -DGLOO_INCLUDE_DIR=...).
if(RAYFUSION_WITH_DISTRIBUTED)
  find_path(GLOO_INCLUDE_DIR gloo/config.h)
  if(NOT GLOO_INCLUDE_DIR)
    message(STATUS "RayFusion: gloo headers (gloo/config.h) not found, distributed training disabled; install libgloo-dev")
    set(RAYFUSION_WITH_DISTRIBUTED OFF)
  endif()
endif()
# Open3D (libopen3d-dev) is optional: only the TSDF reconstruction metrics of `rayfusion eval` need it.
set(RAYFUSION_HAVE_OPEN3D OFF)
if(RAYFUSION_WITH_OPEN3D STREQUAL "AUTO")
  find_package(Open3D QUIET)
elseif(RAYFUSION_WITH_OPEN3D)
  find_package(Open3D REQUIRED)
endif()
if(Open3D_FOUND AND TARGET Open3D::Open3D)
  set(RAYFUSION_HAVE_OPEN3D ON)
  message(STATUS "RayFusion: Open3D ${Open3D_VERSION} found: TSDF reconstruction metrics enabled")
else()
  message(STATUS "RayFusion: Open3D not used (RAYFUSION_WITH_OPEN3D=${RAYFUSION_WITH_OPEN3D}): TSDF reconstruction metrics disabled; install libopen3d-dev and reconfigure to enable them")
endif()
# oneDNN's own API (libdnnl-dev): the library LibTorch runs its convolutions on (Debian's LibTorch links this
# libdnnl.so.2), called directly for inference convolutions with their activation fused (post-ops), which
# LibTorch 1.13 does not expose (src/models/fused_conv.h). Without it those run as a conv and a pass.
find_path(ONEDNN_INCLUDE_DIR oneapi/dnnl/dnnl.hpp)
find_library(ONEDNN_LIBRARY NAMES dnnl)
if(ONEDNN_INCLUDE_DIR AND ONEDNN_LIBRARY)
  set(RAYFUSION_HAVE_ONEDNN ON)
  message(STATUS "RayFusion: oneDNN ${ONEDNN_LIBRARY}: fused inference convolutions enabled")
else()
  set(RAYFUSION_HAVE_ONEDNN OFF)
  message(STATUS "RayFusion: oneDNN headers not found: inference convolutions and activations run unfused; install libdnnl-dev and reconfigure")
endif()
message(STATUS "RayFusion: LibTorch ${Torch_VERSION} from ${Torch_DIR}")
message(STATUS "RayFusion: distributed (Gloo) training: ${RAYFUSION_WITH_DISTRIBUTED}")

if(RAYFUSION_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()

# One precompiled header for <torch/torch.h>, reused by every target (see cmake/RayFusionHelpers.cmake).
rayfusion_setup_pch()

# The layers, bottom-up: src/<layer> builds the library, tests/<layer> tests it.
set(RAYFUSION_LAYERS core geometry data models eval config train bench cli api)
add_subdirectory(src)
add_subdirectory(apps)
add_subdirectory(tests)
# Installing (cmake --install), the CMake package, pkg-config and the Debian package (cpack -G DEB).
include(RayFusionInstall)
