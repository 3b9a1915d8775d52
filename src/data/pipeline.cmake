# Sparse input policies, clips and augmentation, the synthetic generator, prefetching and batching.
list(APPEND RAYFUSION_DATA_PIPELINE_SRCS)
list(APPEND RAYFUSION_DATA_TESTS)
