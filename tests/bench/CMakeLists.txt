find_package(benchmark REQUIRED)
add_executable(camreloc_bench camreloc_bench.cc)
camreloc_configure_target(camreloc_bench)
target_compile_definitions(camreloc_bench PRIVATE CAMRELOC_SHARED_DIR="${CAMRELOC_SHARED_DIR}")
target_link_libraries(camreloc_bench PRIVATE camreloc_localize camreloc_map opencv_imgproc
  opencv_imgcodecs benchmark::benchmark)
