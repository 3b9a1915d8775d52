rayfusion_add_executable(rayfusion SRCS rayfusion.cc DEPS rayfusion_cli)
# The binary lands at build/rayfusion, the path the README uses.
set_target_properties(rayfusion PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
rayfusion_add_executable(rayfusion_bench_model SRCS bench_model.cc DEPS rayfusion_train)
