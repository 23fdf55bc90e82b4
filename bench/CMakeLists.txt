# Benchmarks: timing lives here, never in tests.
add_executable(vo_bench_engine engine_bench.cc)
target_link_libraries(vo_bench_engine PRIVATE vo_core absl::flags absl::flags_parse
                      absl::str_format opencv_imgcodecs)

find_package(benchmark CONFIG)
if(benchmark_FOUND)
  # Stage benchmarks reach into core's private headers on purpose.
  add_executable(vo_bench_stages stages_bench.cc)
  target_include_directories(vo_bench_stages PRIVATE ${PROJECT_SOURCE_DIR}/core/src)
  target_link_libraries(vo_bench_stages PRIVATE vo_core benchmark::benchmark opencv_features2d
                        opencv_imgproc)
endif()
