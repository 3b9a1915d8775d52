rayfusion_add_library(rayfusion_geometry
  SRCS intrinsics.cc pose.cc projection.cc depth_planes.cc
  DEPS rayfusion_core)
