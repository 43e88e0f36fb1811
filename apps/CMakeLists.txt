# Thin apps: parse options, call one library entry point, write outputs.
find_package(CLI11 REQUIRED)
add_executable(camreloc
  camreloc.cc
  cli_common.cc
  cmd_map.cc
  cmd_render.cc
  cmd_synth.cc
  cmd_localize.cc
  cmd_eval.cc
  cmd_pairs.cc
  cmd_train_plot.cc
  cmd_verdict.cc
)
camreloc_configure_target(camreloc)
# The binaries sit at the top of the build folder (build/camreloc, build/camreloc_train).
set_target_properties(camreloc PROPERTIES INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}"
  RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
target_link_libraries(camreloc PRIVATE camreloc_eval camreloc_learned_data camreloc_synthetic
  camreloc_localize camreloc_map CLI11::CLI11 nlohmann_json::nlohmann_json opencv_imgcodecs
  opencv_imgproc OpenMP::OpenMP_CXX)
target_compile_definitions(camreloc PRIVATE CAMRELOC_DEFAULT_MODEL="${CAMRELOC_DEFAULT_MODEL}")
if(TARGET camreloc_learned)
  target_link_libraries(camreloc PRIVATE camreloc_learned)
  target_compile_definitions(camreloc PRIVATE CAMRELOC_HAVE_LEARNED)
endif()

if(TARGET camreloc_training)
  # Trainer: parses options and calls localize/learned/training.h (LibTorch + shards, no PCL/OpenCV).
  add_executable(camreloc_train train.cc)
  camreloc_configure_target(camreloc_train)
  set_target_properties(camreloc_train PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
  target_link_libraries(camreloc_train PRIVATE camreloc_training CLI11::CLI11)
endif()
