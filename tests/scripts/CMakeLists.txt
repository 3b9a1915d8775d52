# The shell scripts under scripts/, run as the user runs them (no build output needed).
add_test(NAME scripts_demo_args_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/demo_args_test.sh)
# scripts/results.sh on fabricated runs in a temporary copy (collect, render, units, replacement).
add_test(NAME scripts_results_test COMMAND ${PROJECT_SOURCE_DIR}/scripts/results_test.sh)
# The code's shape limits over src/ (no file over 600 lines, no function over 80), and the checker itself on
# made-up sources (it must find a long function through comments, strings, lambdas and initialiser lists).
find_package(Python3 COMPONENTS Interpreter QUIET)
if(Python3_Interpreter_FOUND)
  add_test(NAME scripts_check_code_shape
           COMMAND ${Python3_EXECUTABLE} ${PROJECT_SOURCE_DIR}/scripts/check_code_shape.py ${PROJECT_SOURCE_DIR}/src)
  add_test(NAME scripts_check_code_shape_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/check_code_shape_test.sh)
endif()
# scripts/error_by_sample_distance.py on fabricated eval folders with known errors per distance bin.
add_test(NAME scripts_error_by_sample_distance_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/error_by_sample_distance_test.sh)
