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
# The C++ copy-paste example (client/examples/watch_session), built the way
# its comment tells another service to build it.
if(EXAMPLE_SRC)
  run(${CMAKE_COMMAND} -S ${EXAMPLE_SRC} -B ${WORK_DIR}/watch_session
      -DCMAKE_PREFIX_PATH=${PREFIX} -DCMAKE_BUILD_TYPE=Release)
  run(${CMAKE_COMMAND} --build ${WORK_DIR}/watch_session -j2)
endif()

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
set(consumer_rc ${rc})
set(consumer_out "${out}")
set(consumer_err "${err}")
if(EXAMPLE_SRC)
  # A session to follow: the installed vo_client streams the sample and
  # keeps the session; the example watches it from frame 0.
  set(CLIENT ${PREFIX}/bin/vo_client)
  execute_process(COMMAND ${CLIENT} stream --server=127.0.0.1:${PORT} --sequence=${SEQUENCE}
      --keep_session
      --output=${WORK_DIR}/stream.txt
    RESULT_VARIABLE stream_rc OUTPUT_QUIET ERROR_VARIABLE stream_err)
  execute_process(COMMAND ${CLIENT} sessions --server=127.0.0.1:${PORT} --json
    RESULT_VARIABLE sessions_rc OUTPUT_VARIABLE sessions_out ERROR_VARIABLE sessions_err)
  string(REGEX MATCH "\"session_id\": *\"([0-9a-f-]+)\"" id_match "${sessions_out}")
  set(SESSION_ID "${CMAKE_MATCH_1}")
  execute_process(COMMAND ${WORK_DIR}/watch_session/watch_session 127.0.0.1:${PORT} "${SESSION_ID}" 30
    RESULT_VARIABLE watch_rc OUTPUT_VARIABLE watch_out ERROR_VARIABLE watch_err TIMEOUT 60)
endif()
execute_process(COMMAND kill -TERM ${SERVER_PID})
if(NOT consumer_rc EQUAL 0 OR NOT consumer_out MATCHES "^SERVING 0 sessions, p50 of \\{1,2,3\\} = 2")
  message(FATAL_ERROR "consumer against port '${PORT}' failed (${consumer_rc}): ${consumer_out} "
                      "${consumer_err}")
endif()
message(STATUS "installed package works: ${consumer_out}")
if(EXAMPLE_SRC)
  if(NOT stream_rc EQUAL 0 OR NOT sessions_rc EQUAL 0 OR SESSION_ID STREQUAL "")
    message(FATAL_ERROR "could not make a session to watch (stream ${stream_rc}, sessions "
                        "${sessions_rc}): ${stream_err} ${sessions_out} ${sessions_err}")
  endif()
  string(REGEX MATCHALL "frame [0-9]+: " frames "${watch_out}")
  list(LENGTH frames num_frames)
  if(NOT watch_rc EQUAL 0 OR NOT num_frames EQUAL 30 OR
     NOT watch_out MATCHES "frame 29: [0-9.]+ m\ndistance_m=([0-9.]+)\n$")
    message(FATAL_ERROR "watch_session example failed (${watch_rc}, ${num_frames} poses): "
                        "${watch_out} ${watch_err}")
  endif()
  set(WATCH_DISTANCE ${CMAKE_MATCH_1})
  # Its distance is the streamed trajectory's, within 1 % (CMake has no
  # floating point: the trajectory file is summed by Python).
  set(PYTHON /usr/bin/python3)
  if(EXISTS ${PYTHON})
    execute_process(COMMAND ${PYTHON} -c "
import math, sys
rows = [[float(v) for v in l.split()] for l in open(sys.argv[1]) if l.strip()]
p = [(r[3], r[7], r[11]) for r in rows]
d = sum(math.dist(a, b) for a, b in zip(p, p[1:]))
sys.exit(0 if len(rows) == 30 and d > 20 and abs(float(sys.argv[2]) - d) <= 0.01 * d else
         'distance %s is not the trajectory\'s %.6f' % (sys.argv[2], d))
" ${WORK_DIR}/stream.txt ${WATCH_DISTANCE} RESULT_VARIABLE check_rc ERROR_VARIABLE check_err)
    if(NOT check_rc EQUAL 0)
      message(FATAL_ERROR "watch_session example: ${check_err}")
    endif()
  endif()
  message(STATUS "watch_session example works: 30 poses, distance_m=${WATCH_DISTANCE}")
endif()
