# vo_client_lib: the in-process client library (sequence input, engine options
# from YAML, the run loop, scoring, JSON/CSV reports); vo_client_grpc: the gRPC
# client library; vo_client_cli + vo_client: the CLI.
#
# Library files named src/stream_*.cc and src/grpc_*.cc (and
# tests/stream_*_test.cc, tests/grpc_*_test.cc) belong to the gRPC service
# work. They are compiled only when the vo_proto target exists (proto/ is added
# before client/); otherwise src/grpc_disabled.cc stands in for the gRPC
# subcommands.

# glog: Debian 12 ships a CMake package (glog::glog); fall back to pkg-config
# for systems whose libgoogle-glog-dev lacks it.
if(NOT TARGET glog::glog)
  find_package(glog CONFIG QUIET)
  if(NOT TARGET glog::glog)
    find_package(PkgConfig REQUIRED)
    pkg_check_modules(VO_GLOG REQUIRED IMPORTED_TARGET libglog)
    add_library(glog::glog ALIAS PkgConfig::VO_GLOG)
  endif()
endif()

# The vo_client program's own files: flag definitions, the command table and
# help, and one file per command that prints what a library function returns.
# Not part of the installed libraries, so a program that links vo::client gets
# neither vo_client's flags nor the synthetic world.
set(VO_CLIENT_CLI_SOURCES
  src/cli.cc src/flags.cc src/run_command.cc src/eval_command.cc src/plot_command.cc
  src/synth_command.cc)
set(VO_CLIENT_CLI_GRPC_SOURCES
  src/grpc_flags.cc src/stream_command.cc src/batch_command.cc src/grpc_commands.cc)
list(TRANSFORM VO_CLIENT_CLI_SOURCES PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)
list(TRANSFORM VO_CLIENT_CLI_GRPC_SOURCES PREPEND ${CMAKE_CURRENT_SOURCE_DIR}/)

file(GLOB VO_CLIENT_ALL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cc)
file(GLOB VO_CLIENT_GRPC_SOURCES CONFIGURE_DEPENDS
  ${CMAKE_CURRENT_SOURCE_DIR}/src/stream_*.cc ${CMAKE_CURRENT_SOURCE_DIR}/src/grpc_*.cc)
list(REMOVE_ITEM VO_CLIENT_GRPC_SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/src/grpc_disabled.cc
  ${VO_CLIENT_CLI_GRPC_SOURCES})
set(VO_CLIENT_LIB_SOURCES ${VO_CLIENT_ALL_SOURCES})
list(REMOVE_ITEM VO_CLIENT_LIB_SOURCES
  ${CMAKE_CURRENT_SOURCE_DIR}/src/main.cc
  ${CMAKE_CURRENT_SOURCE_DIR}/src/grpc_disabled.cc
  ${VO_CLIENT_CLI_SOURCES} ${VO_CLIENT_CLI_GRPC_SOURCES} ${VO_CLIENT_GRPC_SOURCES})

add_library(vo_client_lib ${VO_CLIENT_LIB_SOURCES})
target_include_directories(vo_client_lib
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(vo_client_lib
  PUBLIC vo_core absl::status absl::statusor absl::strings absl::time
  PRIVATE vo_plot opencv_core opencv_imgcodecs absl::str_format glog::glog)

# The gRPC client library: VoServiceClient, StreamFrames, StreamSequence and
# StreamBatch.
if(TARGET vo_proto)
  if(NOT TARGET gRPC::grpc++)
    find_package(gRPC CONFIG REQUIRED)
  endif()
  if(NOT TARGET protobuf::libprotobuf)
    find_package(Protobuf REQUIRED)
  endif()
  add_library(vo_client_grpc ${VO_CLIENT_GRPC_SOURCES})
  target_include_directories(vo_client_grpc PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
  target_link_libraries(vo_client_grpc PUBLIC vo_client_lib vo_proto vo_wire gRPC::grpc++
    PRIVATE opencv_core opencv_imgcodecs absl::str_format absl::synchronization
            absl::time glog::glog Threads::Threads)
  set(VO_CLIENT_HAS_GRPC 1)
else()
  set(VO_CLIENT_HAS_GRPC 0)
endif()

if(VO_CLIENT_HAS_GRPC)
  add_library(vo_client_cli STATIC ${VO_CLIENT_CLI_SOURCES} ${VO_CLIENT_CLI_GRPC_SOURCES})
  target_link_libraries(vo_client_cli PUBLIC vo_client_grpc)
else()
  add_library(vo_client_cli STATIC ${VO_CLIENT_CLI_SOURCES} src/grpc_disabled.cc)
endif()
target_include_directories(vo_client_cli PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_compile_definitions(vo_client_cli PRIVATE
  VO_VERSION="${PROJECT_VERSION}" VO_CLIENT_HAS_GRPC=${VO_CLIENT_HAS_GRPC})
target_link_libraries(vo_client_cli PUBLIC vo_client_lib vo_sim vo_plot opencv_core
  absl::flags absl::flags_parse absl::flags_reflection absl::status absl::statusor absl::strings
  absl::str_format absl::time glog::glog)

add_executable(vo_client src/main.cc)
target_link_libraries(vo_client PRIVATE vo_client_cli opencv_core absl::flags glog::glog)

if(VO_BUILD_TESTS)
  file(GLOB VO_CLIENT_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/*_test.cc)
  file(GLOB VO_CLIENT_GRPC_TESTS CONFIGURE_DEPENDS
    ${CMAKE_CURRENT_SOURCE_DIR}/tests/stream_*_test.cc ${CMAKE_CURRENT_SOURCE_DIR}/tests/grpc_*_test.cc)
  if(VO_CLIENT_GRPC_TESTS)
    list(REMOVE_ITEM VO_CLIENT_TESTS ${VO_CLIENT_GRPC_TESTS})
  endif()

  # Client tests use the core's test helpers (temp folders, pose matchers).
  add_library(vo_client_test_deps INTERFACE)
  target_link_libraries(vo_client_test_deps INTERFACE vo_client_lib vo_core_test_support
    opencv_imgcodecs)
  target_include_directories(vo_client_test_deps INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/src)
  vo_add_tests(client vo_client_test_deps ${VO_CLIENT_TESTS})

  # The CLI test runs the real binary.
  if(TARGET client_cli_test)
    add_dependencies(client_cli_test vo_client)
    target_link_libraries(client_cli_test PRIVATE vo_sim)
    target_compile_definitions(client_cli_test PRIVATE
      VO_CLIENT_BINARY="$<TARGET_FILE:vo_client>")
  endif()

  if(VO_CLIENT_HAS_GRPC AND VO_CLIENT_GRPC_TESTS)
    vo_add_tests(client vo_client_grpc ${VO_CLIENT_GRPC_TESTS})
  endif()
endif()
