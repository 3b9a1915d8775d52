rayfusion_add_executable(rayfusion SRCS rayfusion.cc DEPS rayfusion_cli)
# The binary lands at build/rayfusion, the path the README uses.
set_target_properties(rayfusion PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
