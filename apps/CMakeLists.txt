# Thin apps: parse options, call one library entry point, write outputs.
find_package(CLI11 REQUIRED)
add_executable(camreloc
  camreloc.cc
  build_info.cc
  cli_common.cc
  cmd_map.cc
  cmd_render.cc
  cmd_synth.cc
  cmd_localize.cc
  cmd_eval.cc
  cmd_pairs.cc
  cmd_train_plot.cc
  cmd_verdict.cc
  cmd_calibrate.cc
  cmd_track.cc
  cmd_survey.cc
)
camreloc_configure_target(camreloc)
# The binaries sit at the top of the build folder (build/camreloc, build/camreloc_train).
set_target_properties(camreloc PROPERTIES INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}"
  RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR})
target_link_libraries(camreloc PRIVATE camreloc_track camreloc_survey camreloc_calib camreloc_eval camreloc_learned_data camreloc_synthetic
  camreloc_localize camreloc_map CLI11::CLI11 nlohmann_json::nlohmann_json opencv_imgcodecs
  opencv_imgproc opencv_videoio OpenMP::OpenMP_CXX)
# The default --model: next to the binary, in <binary>/<bindir-to-datadir>/camreloc/models (an
# install), else the source tree's copy (the build tree's binary).
file(RELATIVE_PATH CAMRELOC_MODEL_DIR_FROM_BIN "${CMAKE_INSTALL_FULL_BINDIR}"
  "${CMAKE_INSTALL_PREFIX}/${CAMRELOC_MODEL_INSTALL_DIR}")
get_filename_component(CAMRELOC_MODEL_FILE_NAME "${CAMRELOC_DEFAULT_MODEL}" NAME)
target_compile_definitions(camreloc PRIVATE
  CAMRELOC_SOURCE_TREE_MODEL="${CAMRELOC_DEFAULT_MODEL}"
  CAMRELOC_BUILD_TREE_BIN_DIR="${PROJECT_BINARY_DIR}"
  CAMRELOC_MODEL_FILE_NAME="${CAMRELOC_MODEL_FILE_NAME}"
  CAMRELOC_MODEL_DIR_FROM_BIN="${CAMRELOC_MODEL_DIR_FROM_BIN}")

# Version, build type and git commit for --version and the "camreloc" object of result files. The
# commit is taken at every build (write_git_commit.cmake; "unknown" outside a git checkout).
set(git_commit_header "${CMAKE_CURRENT_BINARY_DIR}/generated/camreloc_git_commit.h")
add_custom_target(camreloc_git_commit
  COMMAND ${CMAKE_COMMAND} -DSOURCE_DIR=${PROJECT_SOURCE_DIR} -DOUT=${git_commit_header}
    -P ${CMAKE_CURRENT_SOURCE_DIR}/write_git_commit.cmake
  BYPRODUCTS ${git_commit_header}
  COMMENT "camreloc: git commit of the source tree"
  VERBATIM)
add_dependencies(camreloc camreloc_git_commit)
target_include_directories(camreloc PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
target_compile_definitions(camreloc PRIVATE CAMRELOC_VERSION="${PROJECT_VERSION}"
  CAMRELOC_BUILD_TYPE="$<CONFIG>")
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
