# A program of your own on the installed RayFusion package (cmake --install, or the .deb):
#   cmake -S examples/cpp -B /tmp/example -DCMAKE_PREFIX_PATH=<install prefix>   (omit for /usr)
#   cmake --build /tmp/example && /tmp/example/rayfusion_stream MODEL.pt RECORDING OUT_DIR
cmake_minimum_required(VERSION 3.18)
project(rayfusion_stream LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(RayFusion 0.1 REQUIRED)                         # brings OpenCV core with it
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs imgproc)  # this program also reads and resizes images
add_executable(rayfusion_stream stream_folder.cc)
target_link_libraries(rayfusion_stream PRIVATE RayFusion::rayfusion opencv_imgcodecs opencv_imgproc)
