find_package(GTest REQUIRED)

# Tests that read ../shared/data/real skip with a message when it is absent.
get_filename_component(CAMRELOC_SHARED_DIR "${PROJECT_SOURCE_DIR}/../shared" ABSOLUTE)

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
  target_link_libraries(${target} PRIVATE camreloc_test_support camreloc_localize camreloc_map
    GTest::gtest GTest::gtest_main ${ARGN})
  add_test(NAME ${name} COMMAND ${target})
  set_tests_properties(${name} PROPERTIES TIMEOUT 600)
endfunction()

camreloc_add_test(map/camera map/camera_test.cc)
camreloc_add_test(map/renderer map/renderer_test.cc opencv_imgcodecs)
camreloc_add_test(map/scan_io map/scan_io_test.cc)
camreloc_add_test(map/frames_io map/frames_io_test.cc opencv_imgcodecs opencv_imgproc)
camreloc_add_test(map/georeference map/georeference_test.cc)
camreloc_add_test(map/tiled_map map/tiled_map_test.cc)
camreloc_add_test(map/synthetic map/synthetic_test.cc opencv_imgcodecs opencv_imgproc)
camreloc_add_test(localize/pose_perturbation localize/pose_perturbation_test.cc)
camreloc_add_test(localize/pnp localize/pnp_test.cc)
camreloc_add_test(localize/localizer localize/localizer_test.cc opencv_imgcodecs opencv_imgproc)
camreloc_add_test(localize/evaluation localize/evaluation_test.cc opencv_imgcodecs opencv_imgproc)
camreloc_add_test(apps/cli apps/cli_test.cc opencv_imgcodecs opencv_core nlohmann_json::nlohmann_json)
add_dependencies(test_apps_cli camreloc)
if(TARGET camreloc_learned)
  camreloc_add_test(localize/learned localize/learned_test.cc camreloc_learned camreloc_learned_data torch
    nlohmann_json::nlohmann_json opencv_imgproc)
  target_compile_definitions(test_localize_learned PRIVATE
    CAMRELOC_SHIPPED_MODEL="${CAMRELOC_DEFAULT_MODEL}")
endif()
