# `cmake --install build --prefix P` and `cpack -G DEB`: the shared library and its public headers, the
# `rayfusion` binary, the configs, a CMake package (find_package(RayFusion) -> RayFusion::rayfusion) and a
# pkg-config file. Only OpenCV is a public dependency; the static layer libraries are linked into
# librayfusion.so privately and are neither installed nor exported.
include(CMakePackageConfigHelpers)

set(RAYFUSION_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/RayFusion)

install(TARGETS rayfusion EXPORT RayFusionTargets
        LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/include/rayfusion DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(TARGETS rayfusion_bin RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/configs/ DESTINATION ${CMAKE_INSTALL_DATADIR}/rayfusion/configs)
install(EXPORT RayFusionTargets NAMESPACE RayFusion:: FILE RayFusionTargets.cmake DESTINATION ${RAYFUSION_CMAKE_DIR})

configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/RayFusionConfig.cmake.in
                              ${PROJECT_BINARY_DIR}/RayFusionConfig.cmake INSTALL_DESTINATION ${RAYFUSION_CMAKE_DIR})
# 0.x: a minor version may change the API.
write_basic_package_version_file(${PROJECT_BINARY_DIR}/RayFusionConfigVersion.cmake
                                 VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/RayFusionConfig.cmake ${PROJECT_BINARY_DIR}/RayFusionConfigVersion.cmake
        DESTINATION ${RAYFUSION_CMAKE_DIR})

# pkg-config: paths relative to the .pc file, so that the same file serves every prefix (cpack's /usr too).
file(RELATIVE_PATH RAYFUSION_PC_TO_PREFIX /${CMAKE_INSTALL_LIBDIR}/pkgconfig /)
configure_file(${PROJECT_SOURCE_DIR}/cmake/rayfusion.pc.in ${PROJECT_BINARY_DIR}/rayfusion.pc @ONLY)
install(FILES ${PROJECT_BINARY_DIR}/rayfusion.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

# The Debian package: rayfusion_<version>_amd64.deb, installing under /usr. Depends: from dpkg-shlibdeps
# (the runtime packages of every library the binary and librayfusion.so load: libtorch1.13, libopencv-*,
# libyaml-cpp0.7, ...); building against it needs OpenCV's headers too, hence the recommendation.
set(CPACK_PACKAGE_NAME rayfusion)
set(CPACK_PACKAGE_VENDOR "RayFusion C++ authors")
set(CPACK_PACKAGE_CONTACT "RayFusion C++ authors")
set(CPACK_PACKAGE_DESCRIPTION_SUMMARY "Sparse depth video completion (RayFusion, ECCV 2024) on LibTorch: library, headers and CLI")
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_RESOURCE_FILE_LICENSE ${PROJECT_SOURCE_DIR}/LICENSE)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)  # rayfusion_<version>_<arch>.deb
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_RECOMMENDS "libopencv-dev")
set(CPACK_GENERATOR DEB)
include(CPack)
