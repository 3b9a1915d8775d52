# Sparse input policies, clips and augmentation, the synthetic generator, prefetching and batching.
list(APPEND RAYFUSION_DATA_PIPELINE_SRCS
  sparse_sampler.cc
  clip_dataset.cc
  batch.cc
  prefetch_loader.cc
  synthetic_generator.cc)
