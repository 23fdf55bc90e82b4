# vo_sim: the synthetic world (a textured road scene, a camera path, traffic,
# sensor noise) rendered as stereo frames with exact ground truth. Tests and
# `vo_client synth` use it; the engine and the server do not, so it is a
# library of its own rather than part of vo_core.
file(GLOB VO_SIM_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cc)
add_library(vo_sim ${VO_SIM_SOURCES})
target_include_directories(vo_sim
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>
  PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(vo_sim
  PUBLIC vo_core opencv_core absl::status absl::statusor absl::strings
  PRIVATE opencv_imgproc opencv_imgcodecs absl::str_format)

if(VO_BUILD_TESTS)
  # The test reaches into the scene's private header to check the layout.
  add_library(vo_sim_test_deps INTERFACE)
  target_link_libraries(vo_sim_test_deps INTERFACE vo_sim vo_core_test_support)
  target_include_directories(vo_sim_test_deps INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/src)
  # Registered under core/ like the engine tests, so `ctest -L core` and the
  # core/ name filters keep covering it.
  file(GLOB VO_SIM_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/*_test.cc)
  vo_add_tests(core vo_sim_test_deps ${VO_SIM_TESTS})
endif()
