# cmake -DBUILD_DIR=... -DWORK_DIR=... -DCONSUMER_SRC=... -P CheckInstall.cmake
#
# Installs the build tree to WORK_DIR/prefix, builds the consumer project
# against it with find_package(vo_client), then runs the consumer against the
# installed vo_server (127.0.0.1, ephemeral port).
file(REMOVE_RECURSE ${WORK_DIR})
set(PREFIX ${WORK_DIR}/prefix)
function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "failed (${rc}): ${ARGN}\n${out}\n${err}")
  endif()
  set(RUN_OUTPUT "${out}" PARENT_SCOPE)
endfunction()

run(${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${PREFIX})
foreach(f bin/vo_server bin/vo_client include/vo/client/stream_client.h
          include/vo/core/stereo_odometry.h include/vo/v1/visual_odometry.grpc.pb.h
          lib/cmake/vo_client/vo_client-config.cmake)
  if(NOT EXISTS ${PREFIX}/${f})
    message(FATAL_ERROR "not installed: ${f}")
  endif()
endforeach()
run(${CMAKE_COMMAND} -S ${CONSUMER_SRC} -B ${WORK_DIR}/consumer -DCMAKE_PREFIX_PATH=${PREFIX}
    -DCMAKE_BUILD_TYPE=Release)
run(${CMAKE_COMMAND} --build ${WORK_DIR}/consumer -j2)

# The installed server, on a free port; the consumer reports its health.
set(PORT_FILE ${WORK_DIR}/port)
execute_process(COMMAND sh -c "'${PREFIX}/bin/vo_server' --listen=127.0.0.1:0 --port_file='${PORT_FILE}' >'${WORK_DIR}/server.log' 2>&1 & echo $!"
  OUTPUT_VARIABLE SERVER_PID OUTPUT_STRIP_TRAILING_WHITESPACE)
set(PORT "")
foreach(i RANGE 300)
  if(EXISTS ${PORT_FILE})
    file(READ ${PORT_FILE} PORT)
    string(STRIP "${PORT}" PORT)
    if(PORT MATCHES "^[0-9]+$")
      break()
    endif()
  endif()
  execute_process(COMMAND sleep 0.1)
endforeach()
execute_process(COMMAND ${WORK_DIR}/consumer/consumer 127.0.0.1:${PORT}
  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
execute_process(COMMAND kill -TERM ${SERVER_PID})
if(NOT rc EQUAL 0 OR NOT out MATCHES "^SERVING 0 sessions, p50 of \\{1,2,3\\} = 2")
  message(FATAL_ERROR "consumer against port '${PORT}' failed (${rc}): ${out} ${err}")
endif()
message(STATUS "installed package works: ${out}")
