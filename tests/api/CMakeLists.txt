# The streaming API (src/api/, librayfusion.so) as its users build against it: depth_completer_test includes
# the public header only and links the shared library (no internal header, no PCH, no LibTorch). The
# fixture (a recording, a checkpoint, exports) is made once by the real binary (make_fixture.sh).
set(RAYFUSION_API_FIXTURE ${CMAKE_CURRENT_BINARY_DIR}/fixture)
add_test(NAME api_fixture COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/make_fixture.sh $<TARGET_FILE:rayfusion_bin>
         ${RAYFUSION_API_FIXTURE})
set_tests_properties(api_fixture PROPERTIES FIXTURES_SETUP api_fixture)

add_executable(depth_completer_test depth_completer_test.cc)
target_link_libraries(depth_completer_test PRIVATE RayFusion::rayfusion opencv_imgcodecs opencv_imgproc GTest::gtest_main)
target_compile_options(depth_completer_test PRIVATE ${RAYFUSION_WARNING_FLAGS})
add_dependencies(depth_completer_test rayfusion_bin)  # the fixture runs the binary
gtest_discover_tests(depth_completer_test
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR}
  PROPERTIES ENVIRONMENT "RAYFUSION_API_FIXTURE=${RAYFUSION_API_FIXTURE}" FIXTURES_REQUIRED api_fixture
  DISCOVERY_TIMEOUT 60)

# End to end: install to a temporary prefix, build examples/cpp against that prefix only, run it and
# examples/python on the fixture's recording and compare both with `rayfusion infer --npy`.
add_test(NAME api_examples_test COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/examples_test.sh $<TARGET_FILE:rayfusion_bin>
         ${PROJECT_BINARY_DIR} ${RAYFUSION_API_FIXTURE})
set_tests_properties(api_examples_test PROPERTIES FIXTURES_REQUIRED api_fixture TIMEOUT 300)
