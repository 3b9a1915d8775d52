# The tests, mirroring src/ (tests/<layer>/foo_test.cc tests src/<layer>/foo.h), the fuzz harness, and the
# helpers they share (support/, the rayfusion_testing library every test links). Each test is registered
# with ctest by rayfusion_add_test (cmake/RayFusionHelpers.cmake).
if(NOT RAYFUSION_BUILD_TESTS)
  return()
endif()
add_subdirectory(support)
foreach(layer ${RAYFUSION_LAYERS})
  add_subdirectory(${layer})
endforeach()
add_subdirectory(fuzz)
add_subdirectory(scripts)
