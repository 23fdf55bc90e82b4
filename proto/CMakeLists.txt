# vo_proto: the generated C++ messages and gRPC stubs of the vo.v1 contract,
# plus the standard grpc.health.v1 stubs (from Debian's grpc-proto) so clients
# can probe health without hand-written messages. vo_wire: the conversions
# between those messages and core types that both ends need (calibration,
# options, poses). Server and client share nothing but these two libraries.
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)

set(VO_GRPC_PROTO_DIR /usr/share/grpc-proto CACHE PATH
    "Folder holding grpc/health/v1/health.proto (Debian package grpc-proto)")
if(NOT EXISTS ${VO_GRPC_PROTO_DIR}/grpc/health/v1/health.proto)
  message(FATAL_ERROR "grpc/health/v1/health.proto not found under ${VO_GRPC_PROTO_DIR}; "
                      "install grpc-proto or set VO_GRPC_PROTO_DIR")
endif()

set(VO_PROTO_FILES ${CMAKE_CURRENT_SOURCE_DIR}/vo/v1/visual_odometry.proto)
set(VO_HEALTH_PROTO ${VO_GRPC_PROTO_DIR}/grpc/health/v1/health.proto)
set(VO_PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${VO_PROTO_OUT})

add_library(vo_proto ${VO_PROTO_FILES})
foreach(lang_args
    "LANGUAGE;cpp"
    "LANGUAGE;grpc;GENERATE_EXTENSIONS;.grpc.pb.h;.grpc.pb.cc;PLUGIN;protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>")
  protobuf_generate(TARGET vo_proto ${lang_args}
    IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
    PROTOC_OUT_DIR ${VO_PROTO_OUT})
endforeach()

# protobuf_generate (CMake 3.25) names outputs relative to this source folder,
# which a file under /usr/share cannot be: the health stubs get a plain rule.
set(VO_HEALTH_GEN
  ${VO_PROTO_OUT}/grpc/health/v1/health.pb.h ${VO_PROTO_OUT}/grpc/health/v1/health.pb.cc
  ${VO_PROTO_OUT}/grpc/health/v1/health.grpc.pb.h ${VO_PROTO_OUT}/grpc/health/v1/health.grpc.pb.cc)
add_custom_command(
  OUTPUT ${VO_HEALTH_GEN}
  COMMAND protobuf::protoc -I${VO_GRPC_PROTO_DIR}
    --cpp_out=${VO_PROTO_OUT} --grpc_out=${VO_PROTO_OUT}
    --plugin=protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>
    ${VO_HEALTH_PROTO}
  DEPENDS ${VO_HEALTH_PROTO} protobuf::protoc gRPC::grpc_cpp_plugin
  COMMENT "Generating grpc.health.v1 stubs")
target_sources(vo_proto PRIVATE ${VO_HEALTH_GEN})

target_include_directories(vo_proto SYSTEM PUBLIC
  $<BUILD_INTERFACE:${VO_PROTO_OUT}> $<INSTALL_INTERFACE:include>)
target_link_libraries(vo_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
# Generated code is not ours to warn about.
target_compile_options(vo_proto PRIVATE -w)
set_target_properties(vo_proto PROPERTIES EXPORT_NAME proto VO_PROTO_GEN_DIR ${VO_PROTO_OUT})

add_library(vo_wire src/core_conversion.cc src/track_result_conversion.cc)
target_include_directories(vo_wire PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(vo_wire PUBLIC vo_proto vo_core absl::status absl::statusor
  PRIVATE opencv_core absl::strings)
if(VO_BUILD_TESTS)
  vo_add_tests(wire vo_wire ${CMAKE_CURRENT_SOURCE_DIR}/tests/core_conversion_test.cc
    ${CMAKE_CURRENT_SOURCE_DIR}/tests/track_result_conversion_test.cc)
endif()

# Python stubs for the interop test (tests/interop), generated only when the
# Python plugin is there.
find_program(VO_GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(VO_GRPC_PYTHON_PLUGIN)
  set(VO_PROTO_PY_OUT ${CMAKE_CURRENT_BINARY_DIR}/python)
  file(MAKE_DIRECTORY ${VO_PROTO_PY_OUT})
  # The health stubs go to the module grpc_health.v1 (as in PyPI's
  # grpcio-health-checking): a package named grpc would shadow grpcio itself.
  set(VO_HEALTH_PY_PROTO_DIR ${CMAKE_CURRENT_BINARY_DIR}/python_protos)
  configure_file(${VO_HEALTH_PROTO} ${VO_HEALTH_PY_PROTO_DIR}/grpc_health/v1/health.proto COPYONLY)
  set(VO_PROTO_PY_FILES
    ${VO_PROTO_PY_OUT}/vo/v1/visual_odometry_pb2.py
    ${VO_PROTO_PY_OUT}/vo/v1/visual_odometry_pb2_grpc.py
    ${VO_PROTO_PY_OUT}/grpc_health/v1/health_pb2.py
    ${VO_PROTO_PY_OUT}/grpc_health/v1/health_pb2_grpc.py)
  add_custom_command(
    OUTPUT ${VO_PROTO_PY_FILES}
    COMMAND protobuf::protoc
      -I${CMAKE_CURRENT_SOURCE_DIR} -I${VO_HEALTH_PY_PROTO_DIR}
      --python_out=${VO_PROTO_PY_OUT} --grpc_python_out=${VO_PROTO_PY_OUT}
      --plugin=protoc-gen-grpc_python=${VO_GRPC_PYTHON_PLUGIN}
      ${VO_PROTO_FILES} ${VO_HEALTH_PY_PROTO_DIR}/grpc_health/v1/health.proto
    DEPENDS ${VO_PROTO_FILES} ${VO_HEALTH_PROTO}
    COMMENT "Generating Python stubs for vo.v1 and grpc.health.v1")
  add_custom_target(vo_proto_python ALL DEPENDS ${VO_PROTO_PY_FILES})
  set(VO_PROTO_PYTHON_DIR ${VO_PROTO_PY_OUT} CACHE INTERNAL "Generated Python stubs")
endif()
