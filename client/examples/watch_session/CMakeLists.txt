# Another service's build: the installed client package, found by CMake.
#   cmake -S client/examples/watch_session -B b -DCMAKE_PREFIX_PATH=/opt/stereo-vo
cmake_minimum_required(VERSION 3.22)
project(watch_session LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(vo_client 0.1 REQUIRED)
add_executable(watch_session watch_session.cc)
target_link_libraries(watch_session PRIVATE vo::client)
