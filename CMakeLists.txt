cmake_minimum_required(VERSION 3.22)
project(stereo_vo VERSION 0.1.0 LANGUAGES CXX)

# Release by default: the engine's speed targets are for optimised builds.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# No -march=native and no -ffast-math: results must be identical on every machine
# of this kind, and -ffast-math would also turn the NaN checks into no-ops.
add_compile_options(-Wall -Wextra)

option(VO_BUILD_TESTS "Build the unit and end-to-end tests" ON)
option(VO_BUILD_SERVICE "Build the gRPC server and streaming client" ON)
option(VO_BUILD_BENCH "Build the benchmarks" ON)
set(VO_SANITIZE "" CACHE STRING "Sanitizer build: address or thread (empty for none)")
if(VO_SANITIZE STREQUAL "address")
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
elseif(VO_SANITIZE STREQUAL "thread")
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()

find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d video)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(absl CONFIG REQUIRED)
find_package(Threads REQUIRED)

if(VO_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
endif()

# vo_add_tests(<component> <library> <files...>): one binary per *_test.cc, registered
# with CTest as <component>/<name> (the colmap convention), so one broken test file
# never hides the others.
function(vo_add_tests component library)
  foreach(src ${ARGN})
    get_filename_component(name ${src} NAME_WE)
    set(target ${component}_${name})
    add_executable(${target} ${src})
    target_link_libraries(${target} PRIVATE ${library} GTest::gtest_main GTest::gmock)
    set_target_properties(${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
    target_compile_definitions(${target} PRIVATE
      VO_SOURCE_DIR="${PROJECT_SOURCE_DIR}" VO_BINARY_DIR="${CMAKE_BINARY_DIR}")
    gtest_discover_tests(${target} TEST_PREFIX "${component}/${name}." DISCOVERY_TIMEOUT 60
      PROPERTIES LABELS "${component}")
  endforeach()
endfunction()

add_subdirectory(core)
# proto/ before client/: client/ builds its gRPC subcommands only when the
# vo_proto target exists.
if(VO_BUILD_SERVICE)
  add_subdirectory(proto)
endif()
add_subdirectory(client)
if(VO_BUILD_SERVICE)
  add_subdirectory(server)
endif()
if(VO_BUILD_TESTS AND VO_BUILD_SERVICE)
  add_subdirectory(tests)
endif()
if(VO_BUILD_BENCH)
  add_subdirectory(bench)
endif()
