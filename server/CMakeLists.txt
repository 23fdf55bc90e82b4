# vo_server_lib: the gRPC service (sessions, Track/Watch reactors, metrics)
# and the vo_server binary. Depends on core and the proto library only.
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
if(NOT TARGET glog::glog)
  find_package(glog CONFIG REQUIRED)
endif()
find_package(PkgConfig REQUIRED)
# Debian's libcpp-httplib-dev is a compiled library; its .pc carries the
# OpenSSL/zlib/brotli defines the library was built with (ABI).
pkg_check_modules(VO_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

find_package(OpenSSL REQUIRED)  # libcrypto: token digests, TLS file checks (gRPC uses it too)
# The Foxglove endpoint: websocketpp (libwebsocketpp-dev) over standalone Asio
# (libasio-dev), JSON with nlohmann-json3-dev; all three are header-only.
find_path(VO_WEBSOCKETPP_INCLUDE websocketpp/server.hpp REQUIRED)
find_path(VO_ASIO_INCLUDE asio.hpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)

add_library(vo_server_lib
  src/auth.cc
  src/checkpoint_store.cc
  src/foxglove_handshake.cc
  src/foxglove_messages.cc
  src/foxglove_server.cc
  src/foxglove_session_feed.cc
  src/legacy_checkpoint_format.cc
  src/metrics.cc
  src/proto_conversion.cc
  src/session.cc
  src/session_builder.cc
  src/session_lease.cc
  src/session_registry.cc
  src/status_conversion.cc
  src/tls.cc
  src/track_reactor.cc
  src/vo_server.cc
  src/vo_service.cc
  src/watch_reactor.cc
  src/web_event_stream.cc
  src/web_server.cc
  src/worker_pool.cc)
target_include_directories(vo_server_lib
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)

# The checkpoint records (proto/checkpoint.proto): the server's own file
# format, compiled into the library and never installed with vo.v1.
set(VO_CHECKPOINT_PROTO ${CMAKE_CURRENT_SOURCE_DIR}/proto/checkpoint.proto)
set(VO_SERVER_PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${VO_SERVER_PROTO_OUT})
add_custom_command(
  OUTPUT ${VO_SERVER_PROTO_OUT}/checkpoint.pb.h ${VO_SERVER_PROTO_OUT}/checkpoint.pb.cc
  COMMAND protobuf::protoc -I${CMAKE_CURRENT_SOURCE_DIR}/proto -I${PROJECT_SOURCE_DIR}/proto
    --cpp_out=${VO_SERVER_PROTO_OUT} ${VO_CHECKPOINT_PROTO}
  DEPENDS ${VO_CHECKPOINT_PROTO} protobuf::protoc
  COMMENT "Generating the checkpoint records")
target_sources(vo_server_lib PRIVATE ${VO_SERVER_PROTO_OUT}/checkpoint.pb.cc)
# Generated code is not ours to warn about.
set_source_files_properties(${VO_SERVER_PROTO_OUT}/checkpoint.pb.cc PROPERTIES COMPILE_OPTIONS -w)
target_include_directories(vo_server_lib SYSTEM PRIVATE ${VO_SERVER_PROTO_OUT})

# The web view's files (web/), compiled in as byte arrays: the binary serves
# its pages with nothing to install and nothing fetched at run time.
file(GLOB VO_WEB_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/web/*.html
  ${CMAKE_CURRENT_SOURCE_DIR}/web/*.js ${CMAKE_CURRENT_SOURCE_DIR}/web/*.css)
add_custom_command(
  OUTPUT ${VO_SERVER_PROTO_OUT}/web_assets.cc
  COMMAND ${CMAKE_COMMAND} -DOUT=${VO_SERVER_PROTO_OUT}/web_assets.cc -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/web
    -P ${CMAKE_CURRENT_SOURCE_DIR}/web/embed_web_assets.cmake
  DEPENDS ${VO_WEB_FILES} ${CMAKE_CURRENT_SOURCE_DIR}/web/embed_web_assets.cmake
  COMMENT "Embedding the web view's files")
target_sources(vo_server_lib PRIVATE ${VO_SERVER_PROTO_OUT}/web_assets.cc)
set_source_files_properties(${VO_SERVER_PROTO_OUT}/web_assets.cc PROPERTIES
  INCLUDE_DIRECTORIES ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(vo_server_lib
  PUBLIC vo_core vo_proto vo_wire gRPC::grpc++ absl::status absl::statusor absl::time
  PRIVATE gRPC::grpc++_reflection protobuf::libprotobuf glog::glog PkgConfig::VO_HTTPLIB
          opencv_core opencv_imgcodecs absl::strings absl::str_format Threads::Threads
          OpenSSL::Crypto nlohmann_json::nlohmann_json)
target_include_directories(vo_server_lib SYSTEM PRIVATE ${VO_WEBSOCKETPP_INCLUDE} ${VO_ASIO_INCLUDE})
target_compile_definitions(vo_server_lib PRIVATE ASIO_STANDALONE)

add_executable(vo_server src/main.cc)
target_compile_definitions(vo_server PRIVATE VO_VERSION="${PROJECT_VERSION}")
target_link_libraries(vo_server PRIVATE vo_server_lib glog::glog opencv_core
  absl::flags absl::flags_parse absl::flags_usage absl::flags_config absl::strings absl::time)

if(VO_BUILD_TESTS)
  # Unit tests see the private headers (session, registry, conversions).
  add_library(vo_server_test_deps INTERFACE)
  target_include_directories(vo_server_test_deps INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/src)
  target_link_libraries(vo_server_test_deps INTERFACE vo_server_lib vo_core_test_support
    glog::glog opencv_core opencv_imgcodecs absl::strings absl::str_format absl::time
    protobuf::libprotobuf gRPC::grpc++ PkgConfig::VO_HTTPLIB nlohmann_json::nlohmann_json)
  file(GLOB VO_SERVER_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/*_test.cc)
  vo_add_tests(server vo_server_test_deps ${VO_SERVER_TESTS})
endif()

include(GNUInstallDirs)
install(TARGETS vo_server RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
