# libFuzzer harnesses (CAMRELOC_FUZZ=ON, clang): one per reader of untrusted files. Each links the
# instrumented camreloc::map_io; run them as README "Fuzzing" says.
foreach(harness kitti_bin kitti_calib pcd poses frames_json opencalib_json)
  add_executable(fuzz_${harness} ${harness}_fuzz.cc)
  camreloc_configure_target(fuzz_${harness})
  target_include_directories(fuzz_${harness} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(fuzz_${harness} PRIVATE camreloc_map_io opencv_imgcodecs opencv_core)
  target_link_options(fuzz_${harness} PRIVATE -fsanitize=fuzzer)
endforeach()
