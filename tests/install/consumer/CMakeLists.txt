# A stand-alone project that uses the installed client package, the way
# another C++ service would.
cmake_minimum_required(VERSION 3.22)
project(vo_client_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(vo_client 0.1 REQUIRED)
add_executable(consumer main.cc)
target_link_libraries(consumer PRIVATE vo::client)
