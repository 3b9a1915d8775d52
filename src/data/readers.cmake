# Readers, their shared skeleton (indexed_dataset: listing a dataset apart from loading a frame), the dataset
# registry and the load-time resize every reader gets (sources relative to src/data).
list(APPEND RAYFUSION_DATA_READER_SRCS sequence_dataset.cc reader_io.cc indexed_dataset.cc scannet_reader.cc
     void_reader.cc kitti_reader.cc folder_reader.cc tum_reader.cc sevenscenes_reader.cc frame_resize.cc)
list(APPEND RAYFUSION_DATA_TESTS reader_io_test indexed_dataset_test scannet_reader_test void_reader_test
     kitti_reader_test folder_reader_test tum_reader_test sevenscenes_reader_test frame_resize_test)
