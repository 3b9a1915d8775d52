# Readers and the dataset registry (sources relative to src/data).
list(APPEND RAYFUSION_DATA_READER_SRCS sequence_dataset.cc)
list(APPEND RAYFUSION_DATA_TESTS)
