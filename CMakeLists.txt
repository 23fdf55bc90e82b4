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
# of this kind, and -ffast-math would also turn the NaN checks into no-ops. Hot
# integer loops pick an AVX2 version at run time instead (core/src/cpu_dispatch.h).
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

# Tests labelled `slow` besides their component: whole synthetic drives and
# real KITTI frames through the engine, and bench-like end-to-end runs. A
# plain `scripts/test.sh` (and ctest) runs them; the sanitizer runs
# (`scripts/test.sh --sanitize=...`, ctest -LE slow) skip them, because ASan
# makes them 2-3x and TSan 5-15x slower and they add no code paths the other
# tests miss. One regex per entry, matched against the full CTest name
# (<component>/<file>.<Suite>.<Test>); a file's every test: ^<component>/<file>\.
# Times: Release, ctest -j1 on the 2-core CI machine kind (under load).
set(VO_SLOW_TESTS
  # 41 s, 24 s, 13 s: 100+ frame synthetic drives through every front end.
  [[^core/stereo_odometry_test\.StereoOdometry\.AlternativeFrontEndsTrackSyntheticDrive$]]
  [[^core/stereo_odometry_test\.StereoOdometry\.RecoversTrajectoryOnSyntheticDriveWithTurnsAndStop$]]
  [[^core/stereo_odometry_test\.StereoOdometry\.ClientDisparityReplacesOwnDepth$]]
  # 9 s: a 150-frame 30 Hz synthetic drive, rendered once and run twice.
  [[^core/stereo_odometry_test\.StereoOdometry\.HighFrameRateCameraKeepsItsReferenceForHalfAMetre$]]
  # 16 s: a 100-frame synthetic drive, twice per shift, with a miscalibrated right camera.
  [[^core/self_calibration_test\.SelfCalibration\.MeasuresTheOffsetOfAShiftedRightCameraAndRemovesTheScaleError$]]
  # 8-9 s each (40-45 s under ASan): 100+ frame synthetic drives for the
  # self-calibrated radial distortion and offset, and a drive past traffic.
  [[^core/self_calibration_test\.SelfCalibration\.StaysNearZeroOnAPerfectRigAndStartsFromTheGivenValue$]]
  [[^core/self_calibration_test\.SelfCalibration\.MeasuresAResidualRadialDistortionAndRemovesTheTurnError$]]
  [[^core/self_calibration_test\.SelfCalibration\.FindsNoRadialDistortionInPinholeImages$]]
  [[^core/stereo_odometry_test\.StereoOdometry\.TrafficPassingTheWaitingCarIsNotFollowed$]]
  # 9 s, 8 s: two synthetic runs each with a lorry pasted into the frames.
  [[^core/crossing_object_test\.CrossingObject\.StoppedVehicleDoesNotFollowALorryCrossingMostOfTheView$]]
  [[^core/crossing_object_test\.CrossingObject\.DrivingBehindALorryAtTheSameSpeedKeepsTheOwnMotion$]]
  # 25-50 s: the engine on the bundled clip, both shared clips at strides 1-5
  # and four synthetic drives, against committed digests of every frame.
  [[^core/pose_digest_test\.]]
  # 5 s: accuracy on 100 real KITTI 00 frames (skipped when ../shared/data lacks them).
  [[^core/stereo_odometry_test\.StereoOdometry\.SharedKittiClipStaysAccurate$]]
  # 35 s: a batch over several servers, one killed mid-run.
  [[^e2e/batch_failover_test\.BatchFailover\.AllSequencesCompleteIdenticallyWhenAServerDiesMidRun$]]
  # 31 s: eight concurrent streams, each compared with its solo run.
  [[^e2e/concurrent_sessions_test\.ConcurrentSessions\.EightStreamsEachMatchTheirSoloRun$]]
  # 22 s: the bundled sequence streamed once per lossless encoding and run.
  [[^e2e/stream_vs_run_test\.StreamVsRun\.StreamGivesTheSamePosesAsRunForEveryLosslessEncoding$]]
  # 15-30 s: two to four rounds of two concurrent runs, one with a stalled web viewer.
  [[^e2e/web_view_test\.WebView\.StalledViewerDoesNotSlowTrackingAndIsResynchronisedFromTheTrajectory$]]
  # 38 s, 27 s, 37 s: three replicas behind HAProxy, twelve robots; one killed, one drained.
  [[^e2e/load_balancer_test\.]]
  # 37 s: cmake --install, then builds a consumer project against the package
  # (a packaging check; a consumer without -fsanitize cannot link sanitizer builds).
  [[^e2e/install_package$]]
)

# vo_test_labels(<out_var> <test name> <labels...>): <labels>, plus `slow` when
# the name matches VO_SLOW_TESTS (for tests added with add_test).
function(vo_test_labels out_var name)
  set(labels ${ARGN})
  foreach(regex IN LISTS VO_SLOW_TESTS)
    if(name MATCHES "${regex}")
      list(APPEND labels slow)
      break()
    endif()
  endforeach()
  set(${out_var} "${labels}" PARENT_SCOPE)
endfunction()

# vo_label_slow_tests(<target> <labels...>): call right after
# gtest_discover_tests(<target> ... PROPERTIES LABELS <labels>). The discovered
# test names are only known when CTest reads them, so this writes a small CTest
# script, included after the discovered tests, that sets LABELS to
# "<labels>;slow" on those of <target>'s tests matching VO_SLOW_TESTS.
function(vo_label_slow_tests target)
  set(script "${CMAKE_CURRENT_BINARY_DIR}/${target}_slow_labels.cmake")
  set(regexes "")
  foreach(regex IN LISTS VO_SLOW_TESTS)
    string(APPEND regexes "  [==[${regex}]==]\n")
  endforeach()
  list(JOIN ARGN ";" labels)
  file(WRITE "${script}"
    "# Written by vo_label_slow_tests() in CMakeLists.txt.\n"
    "set(vo_slow_regexes\n${regexes})\n"
    "foreach(vo_test IN LISTS ${target}_TESTS)\n"
    "  foreach(vo_regex IN LISTS vo_slow_regexes)\n"
    "    if(vo_test MATCHES \"\${vo_regex}\")\n"
    "      set_tests_properties(\"\${vo_test}\" PROPERTIES LABELS \"${labels};slow\")\n"
    "      break()\n"
    "    endif()\n"
    "  endforeach()\n"
    "endforeach()\n")
  set_property(DIRECTORY APPEND PROPERTY TEST_INCLUDE_FILES "${script}")
endfunction()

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
    vo_label_slow_tests(${target} ${component})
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
