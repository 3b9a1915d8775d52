# Readers, their shared skeleton (indexed_dataset: listing a dataset apart from loading a frame), the dataset
# registry and the load-time resize every reader gets (sources relative to src/data).
list(APPEND RAYFUSION_DATA_READER_SRCS data_options.cc sequence_dataset.cc reader_io.cc indexed_dataset.cc scannet_reader.cc
     void_reader.cc kitti_reader.cc folder_reader.cc tum_reader.cc sevenscenes_reader.cc frame_resize.cc)
