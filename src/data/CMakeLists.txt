# The data layer: one library. Readers (scannet, void, kitti, folder, tum, sevenscenes, the registry) are listed in
# readers.cmake; the pipeline (sparse policies, clips and augmentation, synthetic generator, prefetch
# loader, batching) in pipeline.cmake. Each file lists its sources (the tests are in tests/data).
set(RAYFUSION_DATA_READER_SRCS "")
set(RAYFUSION_DATA_PIPELINE_SRCS "")
include(${CMAKE_CURRENT_SOURCE_DIR}/readers.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/pipeline.cmake)

rayfusion_add_library(rayfusion_data
  SRCS ${RAYFUSION_DATA_READER_SRCS} ${RAYFUSION_DATA_PIPELINE_SRCS}
  DEPS rayfusion_core rayfusion_geometry ${TORCH_LIBRARIES} opencv_core
  PRIVATE_DEPS opencv_imgproc opencv_imgcodecs spdlog::spdlog Threads::Threads)
