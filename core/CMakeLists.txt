# vo_core: the pure VO library. OpenCV + Eigen + Abseil only: a stray gRPC or
# protobuf include here must fail to build, so nothing else is linked.
file(GLOB VO_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cc)
add_library(vo_core ${VO_CORE_SOURCES})
target_include_directories(vo_core
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(vo_core
  PUBLIC opencv_core opencv_imgproc Eigen3::Eigen absl::status absl::statusor absl::strings
  PRIVATE opencv_imgcodecs opencv_features2d opencv_calib3d opencv_video
          absl::str_format Threads::Threads)
target_include_directories(vo_core SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})

if(VO_BUILD_TESTS)
  file(GLOB VO_CORE_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/*_test.cc)
  file(GLOB VO_CORE_TEST_SUPPORT CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_support*.cc)
  add_library(vo_core_test_support STATIC ${VO_CORE_TEST_SUPPORT} ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_support.h)
  set_target_properties(vo_core_test_support PROPERTIES LINKER_LANGUAGE CXX)
  target_include_directories(vo_core_test_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/tests ${CMAKE_CURRENT_SOURCE_DIR}/src)
  target_compile_definitions(vo_core_test_support PRIVATE VO_SOURCE_DIR="${PROJECT_SOURCE_DIR}" VO_BINARY_DIR="${CMAKE_BINARY_DIR}")
  target_link_libraries(vo_core_test_support PUBLIC vo_core opencv_imgcodecs opencv_calib3d GTest::gtest GTest::gmock)
  # Engine tests drive the engine through synthetic scenes.
  add_library(vo_core_test_deps INTERFACE)
  target_link_libraries(vo_core_test_deps INTERFACE vo_core_test_support vo_sim)
  vo_add_tests(core vo_core_test_deps ${VO_CORE_TESTS})
endif()

# Built on vo_core, never linked into it (see their CMakeLists.txt).
add_subdirectory(sim)
add_subdirectory(plot)
