# The data layer: one library. Readers (scannet, void, kitti, folder, tum, sevenscenes, the registry) are listed in
# readers.cmake; the pipeline (sparse policies, clips and augmentation, synthetic generator, prefetch
# loader, batching) in pipeline.cmake. Each file sets its sources and adds its tests.
set(RAYFUSION_DATA_READER_SRCS "")
set(RAYFUSION_DATA_PIPELINE_SRCS "")
include(${CMAKE_CURRENT_SOURCE_DIR}/readers.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/pipeline.cmake)

rayfusion_add_library(rayfusion_data
  SRCS ${RAYFUSION_DATA_READER_SRCS} ${RAYFUSION_DATA_PIPELINE_SRCS}
  DEPS rayfusion_geometry)

foreach(test ${RAYFUSION_DATA_TESTS})
  rayfusion_add_test(data_${test} SRCS ${test}.cc DEPS rayfusion_data)
endforeach()
