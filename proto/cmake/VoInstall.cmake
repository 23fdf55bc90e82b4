# Installation of the service and the client library as a CMake package:
#
#   cmake --install build --prefix /opt/stereo-vo
#   # another project:
#   find_package(vo_client REQUIRED)   # CMAKE_PREFIX_PATH=/opt/stereo-vo
#   target_link_libraries(my_service PRIVATE vo::client)
#
# Installs vo_server and vo_client, the static libraries vo::core, vo::proto, vo::wire,
# vo::client_lib and vo::client (the gRPC client: VoServiceClient,
# StreamFrames), their public headers (core/include, client/include, the
# generated vo/v1 and grpc/health/v1 headers) and vo_client-config.cmake.
#
# Include it from the top-level CMakeLists.txt after every add_subdirectory:
# it installs targets defined in core/, proto/, client/ and server/.
# (tests/CMakeLists.txt, processed last, includes it too; the guard keeps it
# to one inclusion.)
include_guard(GLOBAL)
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

foreach(t vo_core vo_proto vo_wire vo_client_lib vo_client_grpc vo_server vo_client)
  if(NOT TARGET ${t})
    message(STATUS "VoInstall: target ${t} missing; package not installed")
    return()
  endif()
endforeach()

set_target_properties(vo_core PROPERTIES EXPORT_NAME core)
set_target_properties(vo_proto PROPERTIES EXPORT_NAME proto)
set_target_properties(vo_wire PROPERTIES EXPORT_NAME wire)
set_target_properties(vo_client_lib PROPERTIES EXPORT_NAME client_lib)
set_target_properties(vo_client_grpc PROPERTIES EXPORT_NAME client)

# vo_server installs itself (server/CMakeLists.txt).
install(TARGETS vo_client RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(TARGETS vo_core vo_proto vo_wire vo_client_lib vo_client_grpc
  EXPORT vo_clientTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY ${PROJECT_SOURCE_DIR}/core/include/ ${PROJECT_SOURCE_DIR}/proto/include/
  ${PROJECT_SOURCE_DIR}/client/include/
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")
get_target_property(VO_PROTO_GEN_DIR vo_proto VO_PROTO_GEN_DIR)
install(DIRECTORY ${VO_PROTO_GEN_DIR}/
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.pb.h")
install(FILES ${PROJECT_SOURCE_DIR}/proto/vo/v1/visual_odometry.proto
  DESTINATION ${CMAKE_INSTALL_DATADIR}/vo/proto/vo/v1)

set(VO_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/vo_client)
install(EXPORT vo_clientTargets NAMESPACE vo:: DESTINATION ${VO_CMAKE_DIR})
configure_package_config_file(${CMAKE_CURRENT_LIST_DIR}/vo_client-config.cmake.in
  ${CMAKE_BINARY_DIR}/vo_client-config.cmake INSTALL_DESTINATION ${VO_CMAKE_DIR})
write_basic_package_version_file(${CMAKE_BINARY_DIR}/vo_client-config-version.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/vo_client-config.cmake
  ${CMAKE_BINARY_DIR}/vo_client-config-version.cmake DESTINATION ${VO_CMAKE_DIR})
