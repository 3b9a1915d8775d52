# The binary's target is rayfusion_bin (the library is `rayfusion`, librayfusion.so); the file is build/rayfusion,
# the path the README uses.
rayfusion_add_executable(rayfusion_bin SRCS rayfusion.cc DEPS rayfusion_cli)
set_target_properties(rayfusion_bin PROPERTIES OUTPUT_NAME rayfusion RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
