# libFuzzer targets for the parsers and decoders that see untrusted bytes.
#
# A standalone project, built with clang only and never part of the main
# build (scripts/fuzz.sh drives it):
#   CXX=clang++ cmake -S tests/fuzz -B build-fuzz -DVO_SOURCE=$PWD
#   cmake --build build-fuzz -j2
#
# core/ is added as a subdirectory, so its source list and link dependencies
# stay those of the real library; everything here is compiled with
# -fsanitize=fuzzer-no-link,address,undefined (coverage for libFuzzer plus
# ASan/UBSan) and the targets link -fsanitize=fuzzer. Debian's OpenCV, libpng,
# protobuf, ... are not instrumented: libFuzzer gets coverage feedback only
# from our code, so the committed seed corpora matter.
cmake_minimum_required(VERSION 3.22)
project(stereo_vo_fuzz LANGUAGES CXX)

if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "libFuzzer needs clang: configure with CXX=clang++ "
                      "(got ${CMAKE_CXX_COMPILER_ID})")
endif()

get_filename_component(VO_FUZZ_DEFAULT_SOURCE "${CMAKE_CURRENT_SOURCE_DIR}/../.." ABSOLUTE)
set(VO_SOURCE "${VO_FUZZ_DEFAULT_SOURCE}" CACHE PATH "stereo-vo source tree")
option(VO_FUZZ_FRAME "Build fuzz_frame (needs the server sources and protobuf)" ON)

if(NOT CMAKE_BUILD_TYPE)
  # Optimised but with debug info, so crash stacks name lines.
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

# -fno-sanitize-recover: a UBSan finding must stop the run like a crash.
set(VO_FUZZ_SANITIZERS address,undefined)
add_compile_options(-fsanitize=fuzzer-no-link,${VO_FUZZ_SANITIZERS}
                    -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
add_link_options(-fsanitize=${VO_FUZZ_SANITIZERS})

find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d video)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(absl CONFIG REQUIRED)
find_package(Threads REQUIRED)

# The real core library (its tests off).
set(VO_BUILD_TESTS OFF)
add_subdirectory(${VO_SOURCE}/core ${CMAKE_BINARY_DIR}/core)

function(vo_add_fuzzer name)
  add_executable(${name} ${name}.cc)
  target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(${name} PRIVATE vo_core ${ARGN})
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endfunction()

vo_add_fuzzer(fuzz_kitti_calibration)
vo_add_fuzzer(fuzz_stereo_yaml opencv_imgproc)
vo_add_fuzzer(fuzz_trajectory)
vo_add_fuzzer(fuzz_image_decode)
vo_add_fuzzer(fuzz_engine_state opencv_imgproc)

# fuzz_frame: the server's frame validation and decoding (server/src/
# proto_conversion.cc) on a serialized vo.v1.Frame; fuzz_session_config: its
# CreateSessionRequest conversion and validation. Only the message classes
# are generated (no gRPC stubs); status_conversion.cc needs grpc++'s Status.
if(VO_FUZZ_FRAME AND EXISTS ${VO_SOURCE}/server/src/proto_conversion.h)
  find_package(Protobuf REQUIRED)
  find_package(gRPC CONFIG REQUIRED)
  set(VO_FUZZ_PROTO_SRC ${VO_SOURCE}/proto/vo/v1/visual_odometry.proto)
  set(VO_FUZZ_GEN ${CMAKE_BINARY_DIR}/gen)
  file(MAKE_DIRECTORY ${VO_FUZZ_GEN})
  add_custom_command(
    OUTPUT ${VO_FUZZ_GEN}/vo/v1/visual_odometry.pb.h ${VO_FUZZ_GEN}/vo/v1/visual_odometry.pb.cc
    COMMAND protobuf::protoc -I${VO_SOURCE}/proto --cpp_out=${VO_FUZZ_GEN} ${VO_FUZZ_PROTO_SRC}
    DEPENDS ${VO_FUZZ_PROTO_SRC} protobuf::protoc
    COMMENT "Generating vo.v1 messages for fuzz_frame")
  add_library(vo_fuzz_server_conversion STATIC
    ${VO_FUZZ_GEN}/vo/v1/visual_odometry.pb.cc
    ${VO_SOURCE}/proto/src/core_conversion.cc
    ${VO_SOURCE}/proto/src/track_result_conversion.cc
    ${VO_SOURCE}/server/src/proto_conversion.cc
    ${VO_SOURCE}/server/src/status_conversion.cc)
  target_include_directories(vo_fuzz_server_conversion PUBLIC ${VO_SOURCE}/server/src
    ${VO_SOURCE}/proto/include)
  target_include_directories(vo_fuzz_server_conversion SYSTEM PUBLIC ${VO_FUZZ_GEN})
  target_link_libraries(vo_fuzz_server_conversion PUBLIC vo_core protobuf::libprotobuf
    gRPC::grpc++ absl::time absl::strings absl::str_format opencv_core opencv_imgcodecs)
  vo_add_fuzzer(fuzz_frame vo_fuzz_server_conversion opencv_imgproc)
  vo_add_fuzzer(fuzz_session_config vo_fuzz_server_conversion opencv_imgproc)
else()
  message(STATUS "fuzz_frame skipped (VO_FUZZ_FRAME=${VO_FUZZ_FRAME} or no server sources)")
endif()

# The generator of the binary seed inputs (see make_seeds.cc); not a fuzzer.
if(TARGET vo_fuzz_server_conversion)
  add_executable(make_seeds make_seeds.cc)
  target_link_libraries(make_seeds PRIVATE vo_fuzz_server_conversion opencv_imgcodecs opencv_imgproc)
  set_target_properties(make_seeds PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endif()
