# vo_plot: trajectory plots as PNG (top view with metre axes, error panel).
# Only the client's run/stream/plot outputs draw them; keeping the drawing out
# of vo_core keeps the engine library free of a renderer.
add_library(vo_plot ${CMAKE_CURRENT_SOURCE_DIR}/src/trajectory_plot.cc)
target_include_directories(vo_plot
  PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include> $<INSTALL_INTERFACE:include>)
target_link_libraries(vo_plot
  PUBLIC vo_core opencv_core absl::status absl::statusor
  PRIVATE opencv_imgproc opencv_imgcodecs absl::strings absl::str_format)

if(VO_BUILD_TESTS)
  add_library(vo_plot_test_deps INTERFACE)
  target_link_libraries(vo_plot_test_deps INTERFACE vo_plot vo_core_test_support)
  vo_add_tests(core vo_plot_test_deps ${CMAKE_CURRENT_SOURCE_DIR}/tests/trajectory_plot_test.cc)
endif()

# vo_client_lib draws run outputs with it, so it is part of the installed
# vo_client package as vo::plot (proto/cmake/VoInstall.cmake installs the
# export set and the other libraries).
include(GNUInstallDirs)
set_target_properties(vo_plot PROPERTIES EXPORT_NAME plot)
install(TARGETS vo_plot EXPORT vo_clientTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR}
  INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/include/
  DESTINATION ${CMAKE_INSTALL_INCLUDEDIR} FILES_MATCHING PATTERN "*.h")
