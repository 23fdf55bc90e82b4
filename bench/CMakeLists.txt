# Benchmarks: timing lives here, never in tests.
add_executable(vo_bench_engine engine_bench.cc)
target_link_libraries(vo_bench_engine PRIVATE vo_core absl::flags absl::flags_parse
                      absl::str_format opencv_imgcodecs)

# Ground-truth check from one camera (five-point essential matrix).
add_executable(vo_bench_heading heading_check.cc)
target_link_libraries(vo_bench_heading PRIVATE vo_core absl::flags absl::flags_parse
                      absl::strings opencv_calib3d opencv_video opencv_imgproc)

find_package(benchmark CONFIG)
if(benchmark_FOUND)
  # Stage benchmarks reach into core's private headers on purpose.
  add_executable(vo_bench_stages stages_bench.cc)
  target_include_directories(vo_bench_stages PRIVATE ${PROJECT_SOURCE_DIR}/core/src)
  target_link_libraries(vo_bench_stages PRIVATE vo_core benchmark::benchmark opencv_features2d
                        opencv_imgproc)
endif()
