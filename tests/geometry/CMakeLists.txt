rayfusion_add_test(geometry_intrinsics_test SRCS intrinsics_test.cc DEPS rayfusion_geometry)
rayfusion_add_test(geometry_pose_test SRCS pose_test.cc DEPS rayfusion_geometry)
rayfusion_add_test(geometry_projection_test SRCS projection_test.cc DEPS rayfusion_geometry)
# The config tree (train/config_tree.h) is the train library's.
rayfusion_add_test(geometry_depth_planes_test SRCS depth_planes_test.cc DEPS rayfusion_geometry rayfusion_train)
