# The shell scripts under scripts/, run as the user runs them (no build output needed).
add_test(NAME scripts_demo_args_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/demo_args_test.sh)
# scripts/results.sh on fabricated runs in a temporary copy (collect, render, units, replacement).
add_test(NAME scripts_results_test COMMAND ${PROJECT_SOURCE_DIR}/scripts/results_test.sh)
