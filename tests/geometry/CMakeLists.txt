rayfusion_add_tests(PREFIX geometry_ DEPS rayfusion_geometry TESTS intrinsics_test pose_test projection_test)
# It reads the planes from the config tree (config/config_tree.h).
rayfusion_add_test(geometry_depth_planes_test SRCS depth_planes_test.cc DEPS rayfusion_geometry rayfusion_config)
