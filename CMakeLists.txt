cmake_minimum_required(VERSION 3.18)
# PCL's io component needs the C language enabled.
project(camreloc VERSION 0.1.0 LANGUAGES C CXX)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(CAMRELOC_BUILD_TESTS "Build the gtest suite" ON)
option(CAMRELOC_BUILD_BENCHMARKS "Build the Google Benchmark binary camreloc_bench" OFF)
option(CAMRELOC_WITH_TORCH "Build the learned matcher (LibTorch)" ON)
# Shared libraries keep PCL, OctoMap, GeographicLib and yaml-cpp out of the link interface that
# find_package(camreloc) users see.
option(CAMRELOC_SHARED_LIBS "Build camreloc::map and camreloc::localize as shared libraries" ON)
if(CAMRELOC_SHARED_LIBS)
  set(CAMRELOC_LIBRARY_TYPE SHARED)
else()
  set(CAMRELOC_LIBRARY_TYPE STATIC)
endif()

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
list(APPEND CMAKE_MODULE_PATH /usr/share/cmake/geographiclib)

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d features2d)
find_package(PCL 1.10 REQUIRED COMPONENTS common io)
find_package(octomap REQUIRED)
find_package(GeographicLib REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(Threads REQUIRED)

# Standard and warnings, per target (no global flags).
function(camreloc_configure_target target)
  target_compile_features(${target} PUBLIC cxx_std_17)
  set_target_properties(${target} PROPERTIES CXX_EXTENSIONS OFF POSITION_INDEPENDENT_CODE ON)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wno-unused-parameter)
endfunction()

# ---------------------------------------------------------------- camreloc::map
add_library(camreloc_map ${CAMRELOC_LIBRARY_TYPE}
  map/point_cloud.cc
  map/atomic_file.cc
  map/camera.cc
  map/scan_io.cc
  map/frames_io.cc
  map/georeference.cc
  map/tiled_map.cc
  map/free_space_carver.cc
  map/posed_scans.cc
  map/frame_view.cc
  map/renderer.cc
  map/synthetic_scene.cc
  map/synthetic_sensors.cc
  map/synthetic_dataset.cc
)
add_library(camreloc::map ALIAS camreloc_map)
set_target_properties(camreloc_map PROPERTIES EXPORT_NAME map OUTPUT_NAME camreloc_map)
camreloc_configure_target(camreloc_map)
target_include_directories(camreloc_map PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/camreloc>)
target_link_libraries(camreloc_map
  PUBLIC Eigen3::Eigen opencv_core
  PRIVATE opencv_imgproc opencv_imgcodecs ${PCL_LIBRARIES} ${OCTOMAP_LIBRARIES}
          ${GeographicLib_LIBRARIES} nlohmann_json::nlohmann_json yaml-cpp OpenMP::OpenMP_CXX)
target_include_directories(camreloc_map SYSTEM PRIVATE
  ${PCL_INCLUDE_DIRS} ${OCTOMAP_INCLUDE_DIRS} ${GeographicLib_INCLUDE_DIRS})
target_include_directories(camreloc_map SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(camreloc_map PRIVATE ${PCL_DEFINITIONS})
# The renderer's scalar and SIMD kernels agree bit for bit only without fused multiply-adds.
set_source_files_properties(map/renderer.cc PROPERTIES COMPILE_OPTIONS -ffp-contract=off)

# ---------------------------------------------------------------- camreloc::localize
add_library(camreloc_localize ${CAMRELOC_LIBRARY_TYPE}
  localize/pose_perturbation.cc
  localize/pnp.cc
  localize/matcher.cc
  localize/dense_matcher.cc
  localize/sift_matcher.cc
  localize/localizer.cc
  localize/result_pictures.cc
  localize/evaluation.cc
)
add_library(camreloc::localize ALIAS camreloc_localize)
set_target_properties(camreloc_localize PROPERTIES EXPORT_NAME localize OUTPUT_NAME camreloc_localize)
camreloc_configure_target(camreloc_localize)
target_include_directories(camreloc_localize PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>
  $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/camreloc>)
target_link_libraries(camreloc_localize PUBLIC camreloc_map PRIVATE opencv_calib3d opencv_features2d opencv_imgproc opencv_imgcodecs nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX)

# ---------------------------------------------------------------- camreloc::learned (LibTorch)
# Torch-free pieces of the learned matcher: pair shards (read by the trainer, so no OpenCV/PCL),
# geometric ground truth and pair generation (the `camreloc pairs` command).
add_library(camreloc_shard_io OBJECT localize/pair_shard.cc)
camreloc_configure_target(camreloc_shard_io)
target_include_directories(camreloc_shard_io PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>)
target_link_libraries(camreloc_shard_io PRIVATE nlohmann_json::nlohmann_json)
add_library(camreloc_learned_data ${CAMRELOC_LIBRARY_TYPE}
  localize/learned_ground_truth.cc localize/pair_generator.cc $<TARGET_OBJECTS:camreloc_shard_io>)
camreloc_configure_target(camreloc_learned_data)
target_link_libraries(camreloc_learned_data PUBLIC camreloc_localize PRIVATE opencv_imgproc opencv_imgcodecs nlohmann_json::nlohmann_json)
if(CAMRELOC_WITH_TORCH)
  find_package(Torch QUIET)
  if(NOT Torch_FOUND)
    message(STATUS "camreloc: LibTorch not found (set Torch_DIR); building without the learned matcher")
  endif()
endif()
if(CAMRELOC_WITH_TORCH AND Torch_FOUND)
  # The network, losses and weights IO (one compile), shared by the library and the trainer.
  add_library(camreloc_learned_core OBJECT localize/learned_model.cc)
  camreloc_configure_target(camreloc_learned_core)
  target_include_directories(camreloc_learned_core PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}>)
  target_link_libraries(camreloc_learned_core PRIVATE torch nlohmann_json::nlohmann_json)
  add_library(camreloc_learned SHARED localize/learned_matcher.cc $<TARGET_OBJECTS:camreloc_learned_core>)
  add_library(camreloc::learned ALIAS camreloc_learned)
  camreloc_configure_target(camreloc_learned)
  target_link_libraries(camreloc_learned PUBLIC camreloc_localize PRIVATE torch opencv_imgproc nlohmann_json::nlohmann_json)
  # Trainer: LibTorch + shards only (runs where LibTorch runs, no PCL/OpenCV); not a test.
  add_executable(camreloc_train apps/train.cc $<TARGET_OBJECTS:camreloc_learned_core> $<TARGET_OBJECTS:camreloc_shard_io>)
  camreloc_configure_target(camreloc_train)
  target_include_directories(camreloc_train PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(camreloc_train PRIVATE torch nlohmann_json::nlohmann_json)
endif()

# ---------------------------------------------------------------- CLI
find_package(CLI11 REQUIRED)
add_executable(camreloc
  apps/camreloc.cc
  apps/cli_common.cc
  apps/cmd_map.cc
  apps/cmd_render.cc
  apps/cmd_synth.cc
  apps/cmd_localize.cc
  apps/cmd_eval.cc
  apps/cmd_pairs.cc
  apps/cmd_train_plot.cc
)
camreloc_configure_target(camreloc)
set_target_properties(camreloc PROPERTIES INSTALL_RPATH "$ORIGIN/../${CMAKE_INSTALL_LIBDIR}")
target_link_libraries(camreloc PRIVATE camreloc_learned_data camreloc_localize camreloc_map CLI11::CLI11
  nlohmann_json::nlohmann_json opencv_imgcodecs opencv_imgproc OpenMP::OpenMP_CXX)
# The shipped weights of the learned matcher (data/models/README.md); --model overrides.
set(CAMRELOC_DEFAULT_MODEL "${CMAKE_CURRENT_SOURCE_DIR}/data/models/camreloc_learned_cpu.weights")
target_compile_definitions(camreloc PRIVATE CAMRELOC_DEFAULT_MODEL="${CAMRELOC_DEFAULT_MODEL}")
if(TARGET camreloc_learned)
  target_link_libraries(camreloc PRIVATE camreloc_learned)
  target_compile_definitions(camreloc PRIVATE CAMRELOC_HAVE_LEARNED)
endif()

# ---------------------------------------------------------------- install / export
set(CAMRELOC_INSTALL_LIBS camreloc_map camreloc_localize camreloc_learned_data)
if(TARGET camreloc_learned)
  list(APPEND CAMRELOC_INSTALL_LIBS camreloc_learned)
endif()
install(TARGETS ${CAMRELOC_INSTALL_LIBS} EXPORT camrelocTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS camreloc RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(DIRECTORY map localize DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/camreloc
  FILES_MATCHING PATTERN "*.h")
install(EXPORT camrelocTargets NAMESPACE camreloc:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/camreloc)
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/camrelocConfig.cmake.in [=[
@PACKAGE_INIT@
include(CMakeFindDependencyMacro)
find_dependency(Eigen3 3.3 NO_MODULE)
find_dependency(OpenCV 4 COMPONENTS core)
find_dependency(OpenMP COMPONENTS CXX)
include("${CMAKE_CURRENT_LIST_DIR}/camrelocTargets.cmake")
]=])
configure_package_config_file(${CMAKE_CURRENT_BINARY_DIR}/camrelocConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/camrelocConfig.cmake
  INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/camreloc)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/camrelocConfigVersion.cmake
  COMPATIBILITY SameMajorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/camrelocConfig.cmake
  ${CMAKE_CURRENT_BINARY_DIR}/camrelocConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/camreloc)

# ---------------------------------------------------------------- tests and benchmarks
if(CAMRELOC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(CAMRELOC_BUILD_BENCHMARKS)
  add_subdirectory(tests/bench)
endif()
