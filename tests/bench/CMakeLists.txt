# The benchmarks' per-op profile (its FLOP counts and self times on known ops).
rayfusion_add_test(bench_op_profile_test SRCS op_profile_test.cc DEPS rayfusion_bench)
