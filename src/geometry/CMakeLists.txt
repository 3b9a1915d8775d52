rayfusion_add_library(rayfusion_geometry
  SRCS intrinsics.cc pose.cc projection.cc depth_planes.cc
  DEPS rayfusion_core)

rayfusion_add_test(geometry_intrinsics_test SRCS intrinsics_test.cc DEPS rayfusion_geometry)
rayfusion_add_test(geometry_pose_test SRCS pose_test.cc DEPS rayfusion_geometry)
rayfusion_add_test(geometry_projection_test SRCS projection_test.cc DEPS rayfusion_geometry)
rayfusion_add_test(geometry_depth_planes_test SRCS depth_planes_test.cc DEPS rayfusion_geometry)
