# The stereo_vo Python package (client/python, issue #25) and its tests.
# Added from tests/CMakeLists.txt (it needs vo_server and vo_client).
#
# Build: target vo_python_package (in ALL) pip-installs the package into
# ${CMAKE_BINARY_DIR}/python_site, offline, the way a user would:
#   pip install --no-deps --no-index --target DIR client/python
# from a copy of the sources in the build tree (pip builds in place, and the
# source tree stays clean). setup.py generates the gRPC stubs from proto/ then.
#
# Tests: one CTest per tests/test_*.py (python/test_<name>), pytest against
# real vo_server processes on 127.0.0.1 with ephemeral ports. Labelled
# `python` and `e2e` (they start servers: the image build's `ctest -LE e2e`
# leaves them to CI on the host); RUN_SERIAL like the other e2e tests. Without
# python3-grpcio (and protobuf, numpy, pytest, pip) they are skipped with a
# message, except under CI (environment variable CI set at configure time),
# where that is a configure error.
set(VO_PYTHON3 /usr/bin/python3 CACHE FILEPATH "Python with grpcio for the Python client tests")
set(VO_PYTHON_SITE ${CMAKE_BINARY_DIR}/python_site)
file(GLOB VO_PYTHON_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_*.py)

set(VO_PYTHON_MISSING "")
if(NOT EXISTS ${VO_PYTHON3})
  set(VO_PYTHON_MISSING "${VO_PYTHON3} does not exist")
else()
  execute_process(
    COMMAND ${VO_PYTHON3} -c "import setuptools, wheel, pip, grpc, google.protobuf, numpy, pytest"
    RESULT_VARIABLE rc OUTPUT_QUIET ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    string(STRIP "${err}" err)
    string(REGEX REPLACE ".*\n" "" err "${err}")
    set(VO_PYTHON_MISSING "${VO_PYTHON3}: ${err}")
  endif()
endif()
if(NOT VO_PYTHON_MISSING AND NOT VO_GRPC_PYTHON_PLUGIN)
  set(VO_PYTHON_MISSING "grpc_python_plugin not found (protobuf-compiler-grpc)")
endif()

if(VO_PYTHON_MISSING)
  set(hint "apt-get install python3-grpcio python3-protobuf python3-numpy python3-pytest "
           "python3-pip python3-setuptools python3-wheel protobuf-compiler-grpc, or scripts/setup.sh")
  string(JOIN "" hint ${hint})
  if(DEFINED ENV{CI})
    message(FATAL_ERROR "client/python: ${VO_PYTHON_MISSING}; ${hint}")
  endif()
  message(STATUS "client/python: ${VO_PYTHON_MISSING}; the Python client tests are skipped "
                 "(${hint})")
  foreach(test_file IN LISTS VO_PYTHON_TESTS)
    get_filename_component(name ${test_file} NAME_WE)
    add_test(NAME python/${name} COMMAND sh -c
      "echo 'SKIPPED: ${VO_PYTHON_MISSING} (${hint})'; exit 77")
    set_tests_properties(python/${name} PROPERTIES LABELS "python;e2e" SKIP_RETURN_CODE 77)
  endforeach()
  return()
endif()

file(GLOB VO_PYTHON_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/stereo_vo/*.py)
set(VO_PYTHON_STAGE ${CMAKE_CURRENT_BINARY_DIR}/src)
set(VO_PYTHON_STAMP ${VO_PYTHON_SITE}/stereo_vo/_proto/visual_odometry_pb2_grpc.py)
add_custom_command(
  OUTPUT ${VO_PYTHON_STAMP}
  COMMAND ${CMAKE_COMMAND} -E rm -rf ${VO_PYTHON_STAGE}
  COMMAND ${CMAKE_COMMAND} -E copy_directory ${CMAKE_CURRENT_SOURCE_DIR}/stereo_vo
    ${VO_PYTHON_STAGE}/stereo_vo
  COMMAND ${CMAKE_COMMAND} -E rm -rf ${VO_PYTHON_STAGE}/stereo_vo/_proto
    ${VO_PYTHON_STAGE}/stereo_vo/__pycache__
  COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/setup.py ${VO_PYTHON_STAGE}/
  COMMAND ${CMAKE_COMMAND} -E env VO_PROTO_DIR=${PROJECT_SOURCE_DIR}/proto
    PROTOC=${Protobuf_PROTOC_EXECUTABLE} GRPC_PYTHON_PLUGIN=${VO_GRPC_PYTHON_PLUGIN}
    PIP_ROOT_USER_ACTION=ignore
    ${VO_PYTHON3} -m pip install --no-deps --no-index --no-build-isolation --upgrade
      --disable-pip-version-check --quiet --target ${VO_PYTHON_SITE} ${VO_PYTHON_STAGE}
  DEPENDS ${VO_PYTHON_SOURCES} ${CMAKE_CURRENT_SOURCE_DIR}/setup.py
    ${PROJECT_SOURCE_DIR}/proto/vo/v1/visual_odometry.proto
  COMMENT "pip install client/python (stereo_vo) into ${VO_PYTHON_SITE}")
add_custom_target(vo_python_package ALL DEPENDS ${VO_PYTHON_STAMP})

# pytest clears --basetemp itself but does not create its parent.
file(MAKE_DIRECTORY ${CMAKE_BINARY_DIR}/test_tmp/python)
foreach(test_file IN LISTS VO_PYTHON_TESTS)
  get_filename_component(name ${test_file} NAME_WE)
  add_test(NAME python/${name}
    COMMAND ${VO_PYTHON3} -m pytest -q -p no:cacheprovider
      --basetemp=${CMAKE_BINARY_DIR}/test_tmp/python/${name} ${test_file}
    WORKING_DIRECTORY ${CMAKE_CURRENT_BINARY_DIR})
  set_tests_properties(python/${name} PROPERTIES
    ENVIRONMENT "PYTHONPATH=${VO_PYTHON_SITE};PYTHONDONTWRITEBYTECODE=1;VO_SERVER_BINARY=$<TARGET_FILE:vo_server>;VO_CLIENT_BINARY=$<TARGET_FILE:vo_client>"
    LABELS "python;e2e" RUN_SERIAL TRUE TIMEOUT 300)
endforeach()
