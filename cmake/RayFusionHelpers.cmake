# CMake helpers: one line adds a library, a test or an executable (COLMAP style).

set(RAYFUSION_WARNING_FLAGS -Wall -Wextra -Wno-unused-parameter)
# Every object is position-independent, so that the static layer libraries can go into the installed shared
# library (librayfusion.so, src/api/). Set as a flag rather than the POSITION_INDEPENDENT_CODE property: that
# gives executables -fPIE, and GCC refuses a precompiled header built with other PIC settings.
set(RAYFUSION_CODE_FLAGS -fPIC)

macro(rayfusion_setup_ccache)
  if(RAYFUSION_USE_CCACHE)
    find_program(RAYFUSION_CCACHE ccache)
    if(RAYFUSION_CCACHE)
      # Precompiled headers need these sloppiness settings to be cacheable.
      set(CMAKE_CXX_COMPILER_LAUNCHER
          ${CMAKE_COMMAND} -E env "CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime" "CCACHE_BASEDIR=${CMAKE_SOURCE_DIR}"
          ${RAYFUSION_CCACHE})
      message(STATUS "RayFusion: using ccache ${RAYFUSION_CCACHE}")
    endif()
  endif()
endmacro()

function(_rayfusion_common_target_setup target)
  target_compile_options(${target} PRIVATE ${RAYFUSION_WARNING_FLAGS} ${RAYFUSION_CODE_FLAGS})
  target_link_libraries(${target} PRIVATE OpenMP::OpenMP_CXX)  # same flags as the PCH (see CMakeLists.txt)
  if(TARGET rayfusion_pch AND NOT "${target}" STREQUAL "rayfusion_pch")
    target_precompile_headers(${target} REUSE_FROM rayfusion_pch)
    # The precompiled header includes torch, OpenCV core, spdlog, yaml-cpp and nlohmann_json, so a target that
    # reuses it compiles with their include paths, definitions and options (GCC rejects a PCH built with other
    # definitions). A compile requirement only: what a target links is its DEPS / PRIVATE_DEPS.
    target_include_directories(${target} SYSTEM PRIVATE $<TARGET_PROPERTY:rayfusion_pch,INTERFACE_INCLUDE_DIRECTORIES>)
    target_compile_definitions(${target} PRIVATE $<TARGET_PROPERTY:rayfusion_pch,INTERFACE_COMPILE_DEFINITIONS>)
    target_compile_options(${target} PRIVATE $<TARGET_PROPERTY:rayfusion_pch,INTERFACE_COMPILE_OPTIONS>)
  endif()
endfunction()

# The PCH target: an object library whose only job is to compile <torch/torch.h> once.
macro(rayfusion_setup_pch)
  file(WRITE "${CMAKE_BINARY_DIR}/rayfusion_pch.cc" "// Translation unit that owns the precompiled header.\n")
  add_library(rayfusion_pch OBJECT "${CMAKE_BINARY_DIR}/rayfusion_pch.cc")
  # The libraries whose headers are precompiled; every target reusing the PCH gets their compile requirements
  # (_rayfusion_common_target_setup).
  target_link_libraries(rayfusion_pch PUBLIC ${TORCH_LIBRARIES} yaml-cpp spdlog::spdlog nlohmann_json::nlohmann_json ${OpenCV_LIBS})
  target_compile_options(rayfusion_pch PRIVATE ${RAYFUSION_WARNING_FLAGS} ${RAYFUSION_CODE_FLAGS})
  target_link_libraries(rayfusion_pch PRIVATE OpenMP::OpenMP_CXX)
  target_precompile_headers(rayfusion_pch PRIVATE <torch/torch.h> <opencv2/core.hpp> <spdlog/spdlog.h>
                            <yaml-cpp/yaml.h> <nlohmann/json.hpp>)
  set_target_properties(rayfusion_pch PROPERTIES POSITION_INDEPENDENT_CODE OFF)
endmacro()

# rayfusion_add_library(NAME SRCS a.cc b.cc DEPS lib1 lib2 PRIVATE_DEPS lib3)
#   DEPS: what the library's headers include (linked PUBLIC: its users compile and link with them too);
#   PRIVATE_DEPS: what only its .cc files use (linked PRIVATE: a static library still hands them to the final
#   link, but their include paths and definitions stay inside the library).
function(rayfusion_add_library name)
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(${name} STATIC ${ARG_SRCS})
  target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR}/src)
  target_link_libraries(${name} PUBLIC ${ARG_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  _rayfusion_common_target_setup(${name})
endfunction()

# rayfusion_add_test(NAME SRCS foo_test.cc DEPS lib1)  -> one GoogleTest executable, discovered by ctest
# (called from tests/<layer>/CMakeLists.txt; every test links rayfusion_testing, tests/support/).
function(rayfusion_add_test name)
  if(NOT RAYFUSION_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SRCS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} rayfusion_testing GTest::gtest_main)
  _rayfusion_common_target_setup(${name})
  gtest_discover_tests(${name}
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
    PROPERTIES ENVIRONMENT "RAYFUSION_SOURCE_DIR=${PROJECT_SOURCE_DIR};RAYFUSION_BINARY_DIR=${CMAKE_BINARY_DIR}"
    DISCOVERY_TIMEOUT 60)
endfunction()

# rayfusion_add_tests(PREFIX layer_ DEPS lib1 TESTS foo_test bar_test)  -> layer_foo_test from foo_test.cc, ...:
# the tests of one layer that link the same libraries, one rayfusion_add_test each.
function(rayfusion_add_tests)
  cmake_parse_arguments(ARG "" "PREFIX" "DEPS;TESTS" ${ARGN})
  foreach(test ${ARG_TESTS})
    rayfusion_add_test(${ARG_PREFIX}${test} SRCS ${test}.cc DEPS ${ARG_DEPS})
  endforeach()
endfunction()

# rayfusion_add_executable(NAME SRCS main.cc DEPS lib1)
function(rayfusion_add_executable name)
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SRCS})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS})
  _rayfusion_common_target_setup(${name})
endfunction()
