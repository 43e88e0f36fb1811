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
# AddressSanitizer + UndefinedBehaviorSanitizer on every camreloc target (README "Sanitizers").
option(CAMRELOC_SANITIZE "Build with -fsanitize=address,undefined" OFF)
# libFuzzer harnesses of the file readers (clang only; implies CAMRELOC_SANITIZE; README "Fuzzing").
option(CAMRELOC_FUZZ "Build the libFuzzer harnesses in tests/fuzz" OFF)
if(CAMRELOC_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "CAMRELOC_FUZZ needs clang (-DCMAKE_CXX_COMPILER=clang++)")
  endif()
  set(CAMRELOC_SANITIZE ON)
endif()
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
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d features2d videoio)
find_package(PCL 1.10 REQUIRED COMPONENTS common io filters kdtree registration)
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
  if(CAMRELOC_SANITIZE)
    # Any UB report is fatal, so that a test or a fuzz run fails on it.
    set(sanitize -fsanitize=address,undefined -fno-sanitize-recover=undefined
      -fno-omit-frame-pointer)
    target_compile_options(${target} PRIVATE ${sanitize})
    target_link_options(${target} PUBLIC -fsanitize=address,undefined)
  endif()
  if(CAMRELOC_FUZZ)
    target_compile_options(${target} PRIVATE -fsanitize=fuzzer-no-link)
  endif()
endfunction()

# camreloc_add_library(<target> <export name> <sources...>): one library of the tree; the folder of
# its sources is its own (map/io -> camreloc_map_io, exported as camreloc::map_io).
function(camreloc_add_library target export_name)
  add_library(${target} ${CAMRELOC_LIBRARY_TYPE} ${ARGN})
  add_library(camreloc::${export_name} ALIAS ${target})
  # Installed libraries find their installed siblings (a consumer's RUNPATH is not inherited).
  set_target_properties(${target} PROPERTIES EXPORT_NAME ${export_name} OUTPUT_NAME ${target}
    INSTALL_RPATH "$ORIGIN")
  camreloc_configure_target(${target})
  target_include_directories(${target} PUBLIC
    $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/camreloc>)
  set_property(GLOBAL APPEND PROPERTY CAMRELOC_INSTALL_LIBS ${target})
endfunction()

# camreloc_install_headers(<headers...>): the public headers of the calling folder (relative to it),
# installed under include/camreloc/<folder>/. Private headers are simply not listed.
function(camreloc_install_headers)
  file(RELATIVE_PATH folder ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_SOURCE_DIR})
  install(FILES ${ARGN} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/camreloc/${folder})
  foreach(header ${ARGN})
    set_property(GLOBAL APPEND PROPERTY CAMRELOC_PUBLIC_HEADERS ${folder}/${header})
  endforeach()
endfunction()

if(CAMRELOC_WITH_TORCH)
  find_package(Torch QUIET)
  if(NOT Torch_FOUND)
    message(STATUS "camreloc: LibTorch not found (set Torch_DIR); building without the learned matcher")
  endif()
endif()

add_subdirectory(map)       # camreloc::map (types, io, store, render) and camreloc::synthetic
add_subdirectory(localize)  # camreloc::localize (+ matchers), camreloc::eval, camreloc::learned*

# ---------------------------------------------------------------- CLI and trainer
# The shipped weights of the learned matcher (data/models/README.md); --model overrides. Installed
# to <prefix>/share/camreloc/models/, where the installed CLI finds them (apps/cli_common.cc).
set(CAMRELOC_DEFAULT_MODEL "${CMAKE_CURRENT_SOURCE_DIR}/data/models/camreloc_learned_cpu.weights")
set(CAMRELOC_MODEL_INSTALL_DIR "${CMAKE_INSTALL_DATADIR}/camreloc/models")
add_subdirectory(apps)

# ---------------------------------------------------------------- install / export
get_property(CAMRELOC_INSTALL_LIBS GLOBAL PROPERTY CAMRELOC_INSTALL_LIBS)
install(TARGETS ${CAMRELOC_INSTALL_LIBS} EXPORT camrelocTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR}
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(TARGETS camreloc RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
if(TARGET camreloc_learned)
  install(FILES ${CAMRELOC_DEFAULT_MODEL} DESTINATION ${CAMRELOC_MODEL_INSTALL_DIR})
endif()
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
# Tests and benchmarks that read ../shared/data/real skip with a message when it is absent.
get_filename_component(CAMRELOC_SHARED_DIR "${PROJECT_SOURCE_DIR}/../shared" ABSOLUTE)
if(CAMRELOC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(CAMRELOC_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
if(CAMRELOC_BUILD_BENCHMARKS)
  add_subdirectory(tests/bench)
endif()
