# Cross-component tests: real vo_server and vo_client processes on
# 127.0.0.1 with ephemeral ports (e2e/), and a Python client built from the
# .proto (interop/). Registered as e2e/<file>.<Suite>.<Test>.
if(NOT TARGET vo_server OR NOT TARGET vo_client_grpc)
  message(WARNING "tests/: vo_server or vo_client_grpc is missing (the client's gRPC "
                  "library needs proto/ to be added before client/); end-to-end tests skipped")
  return()
endif()

if(NOT TARGET glog::glog)
  find_package(glog CONFIG REQUIRED)
endif()
find_package(PkgConfig REQUIRED)
pkg_check_modules(VO_E2E_HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)

add_library(vo_e2e_test_deps INTERFACE)
target_include_directories(vo_e2e_test_deps INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/e2e)
target_link_libraries(vo_e2e_test_deps INTERFACE vo_client_grpc vo_client_lib
  vo_core_test_support PkgConfig::VO_E2E_HTTPLIB absl::strings absl::time Threads::Threads)

# Like vo_add_tests, plus: the binaries they drive, and RUN_SERIAL, because
# these tests measure nothing but still saturate the machine's cores.
file(GLOB VO_E2E_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/e2e/*_test.cc)
foreach(src ${VO_E2E_TESTS})
  get_filename_component(name ${src} NAME_WE)
  set(target e2e_${name})
  add_executable(${target} ${src})
  target_link_libraries(${target} PRIVATE vo_e2e_test_deps GTest::gtest_main GTest::gmock)
  set_target_properties(${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  target_compile_definitions(${target} PRIVATE
    VO_SOURCE_DIR="${PROJECT_SOURCE_DIR}" VO_BINARY_DIR="${CMAKE_BINARY_DIR}"
    VO_SERVER_BINARY="$<TARGET_FILE:vo_server>" VO_CLIENT_BINARY="$<TARGET_FILE:vo_client>")
  add_dependencies(${target} vo_server vo_client)
  gtest_discover_tests(${target} TEST_PREFIX "e2e/${name}." DISCOVERY_TIMEOUT 60
    PROPERTIES LABELS "e2e" RUN_SERIAL TRUE TIMEOUT 600)
  vo_label_slow_tests(${target} e2e)
endforeach()

# Interop: a Python client (Debian's python3-grpcio, stubs generated from the
# .proto by proto/) against a real vo_server.
set(VO_PYTHON3 /usr/bin/python3 CACHE FILEPATH "Python with grpcio for the interop test")
if(EXISTS ${VO_PYTHON3} AND VO_PROTO_PYTHON_DIR)
  execute_process(COMMAND ${VO_PYTHON3} -c "import grpc, google.protobuf"
    RESULT_VARIABLE VO_PYTHON_GRPC_MISSING OUTPUT_QUIET ERROR_QUIET)
  if(VO_PYTHON_GRPC_MISSING EQUAL 0)
    add_test(NAME e2e/interop_python
      COMMAND ${VO_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/interop/python_client_test.py
        --server_binary=$<TARGET_FILE:vo_server>
        --client_binary=$<TARGET_FILE:vo_client>
        --stubs=${VO_PROTO_PYTHON_DIR}
        --sequence=${PROJECT_SOURCE_DIR}/tests/data/kitti00_sample
        --work_dir=${CMAKE_BINARY_DIR}/test_tmp/interop_python)
    vo_test_labels(VO_INTEROP_TEST_LABELS e2e/interop_python e2e)
    set_tests_properties(e2e/interop_python PROPERTIES LABELS "${VO_INTEROP_TEST_LABELS}"
      RUN_SERIAL TRUE TIMEOUT 300)
  else()
    message(STATUS "tests/: ${VO_PYTHON3} lacks grpcio (apt-get install python3-grpcio "
                   "python3-protobuf); interop test skipped")
  endif()
endif()

# The web view in a real browser: Debian's chromium, headless, driven by
# puppeteer-core (tests/web/package-lock.json, installed into the build tree
# by the fixture e2e/web_npm_ci). The page test skips (77) without chromium
# or node_modules, unless CI is set.
find_program(VO_NODE node)
find_program(VO_NPM npm)
if(VO_NODE AND VO_NPM)
  set(VO_WEB_TEST_DIR ${CMAKE_BINARY_DIR}/tests/web)
  add_test(NAME e2e/web_npm_ci
    COMMAND ${CMAKE_COMMAND} -DSRC=${CMAKE_CURRENT_SOURCE_DIR}/web -DDST=${VO_WEB_TEST_DIR}
      -DNPM=${VO_NPM} -P ${CMAKE_CURRENT_SOURCE_DIR}/web/NpmCi.cmake)
  set_tests_properties(e2e/web_npm_ci PROPERTIES FIXTURES_SETUP vo_web_node_modules
    LABELS e2e TIMEOUT 300)
  add_test(NAME e2e/web_session_page
    COMMAND ${VO_NODE} ${CMAKE_CURRENT_SOURCE_DIR}/web/session_page_test.js
      --server_binary=$<TARGET_FILE:vo_server> --client_binary=$<TARGET_FILE:vo_client>
      --sequence=${PROJECT_SOURCE_DIR}/tests/data/kitti00_sample
      --work_dir=${CMAKE_BINARY_DIR}/test_tmp/web_session_page)
  vo_test_labels(VO_WEB_TEST_LABELS e2e/web_session_page e2e)
  set_tests_properties(e2e/web_session_page PROPERTIES FIXTURES_REQUIRED vo_web_node_modules
    ENVIRONMENT "NODE_PATH=${VO_WEB_TEST_DIR}/node_modules" SKIP_RETURN_CODE 77
    LABELS "${VO_WEB_TEST_LABELS}" RUN_SERIAL TRUE TIMEOUT 120)
else()
  message(STATUS "tests/: node or npm missing; the web view's browser test is not registered")
endif()

# The stereo_vo Python package (client/python): pip-installed into the build
# tree, pytest against real servers, and the Python examples of
# client/examples/. CTest names python/test_<file>, label `python`.
add_subdirectory(${PROJECT_SOURCE_DIR}/client/python ${CMAKE_BINARY_DIR}/client/python)

include(${PROJECT_SOURCE_DIR}/proto/cmake/VoInstall.cmake)

# The installed package: cmake --install, then separate projects build
# against it with find_package(vo_client) and talk to the installed server:
# the consumer, and the copy-paste example client/examples/watch_session,
# which must follow a streamed session and print its distance.
add_test(NAME e2e/install_package
  COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${CMAKE_BINARY_DIR}
    -DWORK_DIR=${CMAKE_BINARY_DIR}/test_tmp/install_package
    -DCONSUMER_SRC=${CMAKE_CURRENT_SOURCE_DIR}/install/consumer
    -DEXAMPLE_SRC=${PROJECT_SOURCE_DIR}/client/examples/watch_session
    -DSEQUENCE=${PROJECT_SOURCE_DIR}/tests/data/kitti00_sample
    -P ${CMAKE_CURRENT_SOURCE_DIR}/install/CheckInstall.cmake)
vo_test_labels(VO_INSTALL_TEST_LABELS e2e/install_package e2e)
set_tests_properties(e2e/install_package PROPERTIES LABELS "${VO_INSTALL_TEST_LABELS}"
  RUN_SERIAL TRUE TIMEOUT 900)

# Foxglove: the official WebSocket client from npm (@foxglove/ws-protocol on
# `ws`, tests/foxglove) against vo_server --foxglove_listen. run.sh does
# `npm ci` into the build tree at test time (configure stays offline) and
# skips (exit 77) without node or the packages, except under CI.
foreach(mode stream auth)
  add_test(NAME e2e/foxglove_${mode}
    COMMAND ${PROJECT_SOURCE_DIR}/tests/foxglove/run.sh ${CMAKE_BINARY_DIR}/foxglove_npm ${mode}
      --server_binary=$<TARGET_FILE:vo_server>
      --client_binary=$<TARGET_FILE:vo_client>
      --python=${VO_PYTHON3}
      --python_site=${CMAKE_BINARY_DIR}/python_site
      --sequence=${PROJECT_SOURCE_DIR}/tests/data/kitti00_sample
      --work_dir=${CMAKE_BINARY_DIR}/test_tmp/foxglove_${mode})
  vo_test_labels(VO_FOXGLOVE_TEST_LABELS e2e/foxglove_${mode} e2e)
  set_tests_properties(e2e/foxglove_${mode} PROPERTIES LABELS "${VO_FOXGLOVE_TEST_LABELS}"
    RUN_SERIAL TRUE TIMEOUT 300 SKIP_RETURN_CODE 77)
endforeach()
# The shipped HAProxy configs parse (deploy/haproxy, deploy/k8s/lb); the
# proxy itself is exercised by e2e/load_balancer_test.
add_test(NAME deploy/haproxy_config COMMAND ${PROJECT_SOURCE_DIR}/scripts/haproxy-check.sh)
set_tests_properties(deploy/haproxy_config PROPERTIES LABELS "e2e" SKIP_RETURN_CODE 77 TIMEOUT 60)
