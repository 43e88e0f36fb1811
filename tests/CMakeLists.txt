find_package(GTest REQUIRED)

add_library(camreloc_test_support INTERFACE)
target_compile_definitions(camreloc_test_support INTERFACE
  CAMRELOC_SHARED_DIR="${CAMRELOC_SHARED_DIR}"
  CAMRELOC_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  CAMRELOC_CLI="$<TARGET_FILE:camreloc>")
target_include_directories(camreloc_test_support INTERFACE ${CMAKE_CURRENT_SOURCE_DIR})

# camreloc_add_test(<ctest name> <source> [libs...]): one gtest binary per unit.
function(camreloc_add_test name source)
  string(REPLACE "/" "_" target "test_${name}")
  add_executable(${target} ${source})
  camreloc_configure_target(${target})
  target_link_libraries(${target} PRIVATE camreloc_test_support camreloc_eval camreloc_localize
    camreloc_map camreloc_synthetic
    GTest::gtest GTest::gtest_main ${ARGN})
  add_test(NAME ${name} COMMAND ${target})
  set_tests_properties(${name} PROPERTIES TIMEOUT 600)
endfunction()

camreloc_add_test(map/camera map/camera_test.cc)
camreloc_add_test(map/camera_pose_ypr map/camera_pose_ypr_test.cc)
camreloc_add_test(map/lidar_beams map/lidar_beams_test.cc)
camreloc_add_test(map/render/renderer map/render/renderer_test.cc opencv_imgcodecs)
camreloc_add_test(map/render/intensity_normalization map/render/intensity_normalization_test.cc)
camreloc_add_test(map/io/scan_io map/io/scan_io_test.cc)
camreloc_add_test(map/io/frames_io map/io/frames_io_test.cc opencv_imgcodecs opencv_imgproc)
camreloc_add_test(map/io/fuzz_regressions map/io/fuzz_regressions_test.cc opencv_imgcodecs)
camreloc_add_test(map/store/georeference map/store/georeference_test.cc)
camreloc_add_test(map/store/tiled_map map/store/tiled_map_test.cc)
camreloc_add_test(map/store/pose_refinement map/store/pose_refinement_test.cc)
camreloc_add_test(map/store/scan_agreement map/store/scan_agreement_test.cc)
camreloc_add_test(map/synthetic/synthetic map/synthetic/synthetic_test.cc opencv_imgcodecs opencv_imgproc)
camreloc_add_test(localize/eval/pose_perturbation localize/eval/pose_perturbation_test.cc)
camreloc_add_test(localize/pnp localize/pnp_test.cc)
camreloc_add_test(localize/trajectory_prior localize/trajectory_prior_test.cc)
camreloc_add_test(localize/localizer localize/localizer_test.cc opencv_imgcodecs opencv_imgproc
  OpenMP::OpenMP_CXX)
camreloc_add_test(localize/verdict localize/verdict_test.cc nlohmann_json::nlohmann_json)
camreloc_add_test(localize/eval/evaluation localize/eval/evaluation_test.cc opencv_imgcodecs opencv_imgproc)
camreloc_add_test(localize/calib/calibration localize/calib/calibration_test.cc camreloc_calib
  nlohmann_json::nlohmann_json)
camreloc_add_test(localize/calib/edge_alignment localize/calib/edge_alignment_test.cc camreloc_calib)
camreloc_add_test(localize/track/tracker localize/track/tracker_test.cc camreloc_track opencv_imgproc)
camreloc_add_test(localize/survey/survey localize/survey/survey_test.cc camreloc_survey opencv_imgproc)
camreloc_add_test(localize/eval/report localize/eval/report_test.cc opencv_imgcodecs opencv_imgproc)
camreloc_add_test(apps/cli apps/cli_test.cc camreloc_calib opencv_imgcodecs opencv_videoio opencv_core
  nlohmann_json::nlohmann_json)
add_dependencies(test_apps_cli camreloc)
# The eval report in headless Chromium (skips when chromium is absent; setup.sh installs it).
camreloc_add_test(apps/report_browser apps/report_browser_test.cc opencv_imgcodecs opencv_core
  nlohmann_json::nlohmann_json)
add_dependencies(test_apps_report_browser camreloc)
camreloc_add_test(localize/matchers/template_correlation localize/matchers/template_correlation_test.cc
  opencv_imgproc)
camreloc_add_test(localize/matchers/dense_matcher localize/matchers/dense_matcher_test.cc
  opencv_imgcodecs)
camreloc_add_test(localize/matcher_contract localize/matcher_contract_test.cc opencv_imgproc)
if(TARGET camreloc_learned)
  target_link_libraries(test_localize_matcher_contract PRIVATE camreloc_learned torch)
  target_compile_definitions(test_localize_matcher_contract PRIVATE CAMRELOC_HAVE_LEARNED)
endif()

# Install + outside consumer (find_package, every installed header, no LibTorch headers).
set(CAMRELOC_CONSUMER_LIBS camreloc::map camreloc::synthetic camreloc::localize camreloc::eval
  camreloc::calib
  camreloc::learned_data)
if(TARGET camreloc_learned)
  list(APPEND CAMRELOC_CONSUMER_LIBS camreloc::learned)
endif()
add_test(NAME install/consumer COMMAND ${CMAKE_COMMAND}
  -DBUILD_DIR=${PROJECT_BINARY_DIR} -DSOURCE_DIR=${PROJECT_SOURCE_DIR}
  -DWORK_DIR=${PROJECT_BINARY_DIR}/install_check "-DLIBS=${CAMRELOC_CONSUMER_LIBS}"
  -DLEARNED=$<TARGET_EXISTS:camreloc_learned>
  -P ${CMAKE_CURRENT_SOURCE_DIR}/install/check_install.cmake)
set_tests_properties(install/consumer PROPERTIES TIMEOUT 600)

if(TARGET camreloc_learned)
  camreloc_add_test(localize/learned/learned localize/learned/learned_test.cc camreloc_learned camreloc_learned_data torch
    nlohmann_json::nlohmann_json opencv_imgproc opencv_imgcodecs)
  target_compile_definitions(test_localize_learned_learned PRIVATE
    CAMRELOC_SHIPPED_MODEL="${CAMRELOC_DEFAULT_MODEL}")
  camreloc_add_test(localize/learned/training localize/learned/training_test.cc camreloc_training
    torch nlohmann_json::nlohmann_json)
endif()
