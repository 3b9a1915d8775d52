rayfusion_add_library(rayfusion_geometry
  SRCS intrinsics.cc pose.cc projection.cc depth_planes.cc
  DEPS opencv_core
  PRIVATE_DEPS rayfusion_core ${TORCH_LIBRARIES})
