# Tests across the libraries (the unit tests live beside the code in src/).
add_subdirectory(fuzz)
