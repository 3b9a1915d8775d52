# Readers and their skeleton, then the pipeline (sparse policies, clips and augmentation, batching,
# prefetching, the synthetic generator): one test executable per source file. They read the config tree
# (config/config_tree.h), which the config library assembles.
set(RAYFUSION_DATA_TESTS
  reader_io_test indexed_dataset_test scannet_reader_test void_reader_test kitti_reader_test folder_reader_test
  tum_reader_test sevenscenes_reader_test frame_resize_test
  sparse_sampler_test clip_dataset_test batch_test prefetch_loader_test synthetic_generator_test)
rayfusion_add_tests(PREFIX data_ DEPS rayfusion_data rayfusion_config TESTS ${RAYFUSION_DATA_TESTS})
# It captures the readers' spdlog warnings.
target_link_libraries(data_indexed_dataset_test PRIVATE spdlog::spdlog)
