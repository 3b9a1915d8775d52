# The installed library, librayfusion.so: the streaming API (include/rayfusion/) over the static layer
# libraries, which it links PRIVATELY, so that its users see OpenCV core and nothing else (no LibTorch,
# yaml-cpp or spdlog in the exported interface; cmake/RayFusionInstall.cmake installs and exports it).
add_library(rayfusion SHARED depth_completer.cc)
add_library(RayFusion::rayfusion ALIAS rayfusion)
target_include_directories(rayfusion PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}/include>
                                            $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
target_link_libraries(rayfusion
  PUBLIC opencv_core
  PRIVATE rayfusion_train rayfusion_eval rayfusion_models rayfusion_data rayfusion_geometry rayfusion_core
          ${TORCH_LIBRARIES} spdlog::spdlog opencv_imgproc)
_rayfusion_common_target_setup(rayfusion)
set_target_properties(rayfusion PROPERTIES
  VERSION ${PROJECT_VERSION} SOVERSION ${PROJECT_VERSION_MAJOR}.${PROJECT_VERSION_MINOR}
  EXPORT_NAME rayfusion
  LINK_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/rayfusion.map)
# Export the public API only (rayfusion.map), refuse unresolved symbols at link time rather than at a
# user's load time, and drop libraries no linked object uses.
target_link_options(rayfusion PRIVATE "LINKER:--version-script=${CMAKE_CURRENT_SOURCE_DIR}/rayfusion.map"
                    "LINKER:--no-undefined" "LINKER:--as-needed")
