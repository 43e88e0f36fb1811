# ctest install/consumer: installs the build tree into a fresh prefix, then configures, builds and
# runs tests/install as an outside project would; then runs the installed CLI from another working
# directory: --version, and (LEARNED=ON) a localization of a small synthetic query with the learned
# matcher's default weights, which it must find in the install. Variables: BUILD_DIR, SOURCE_DIR,
# WORK_DIR, LIBS, LEARNED.
file(REMOVE_RECURSE "${WORK_DIR}")
file(MAKE_DIRECTORY "${WORK_DIR}")
set(prefix "${WORK_DIR}/prefix")
execute_process(COMMAND ${CMAKE_COMMAND} --install "${BUILD_DIR}" --prefix "${prefix}"
  RESULT_VARIABLE rc OUTPUT_QUIET)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "cmake --install failed (${rc})")
endif()
foreach(forbidden learned_model.h training.h builtin_matchers.h io_common.h layouts.h json_fields.h)
  file(GLOB_RECURSE found "${prefix}/include/*/${forbidden}")
  if(found)
    message(FATAL_ERROR "private header installed: ${found}")
  endif()
endforeach()
execute_process(COMMAND ${CMAKE_COMMAND} -S "${SOURCE_DIR}/tests/install" -B "${WORK_DIR}/build"
  -DCMAKE_BUILD_TYPE=Release "-DCMAKE_PREFIX_PATH=${prefix}"
  "-DCAMRELOC_INCLUDE_ROOT=${prefix}/include/camreloc" "-DCAMRELOC_CONSUMER_LIBS=${LIBS}"
  RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "configuring the consumer failed (${rc})")
endif()
execute_process(COMMAND ${CMAKE_COMMAND} --build "${WORK_DIR}/build" RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "building the consumer failed (${rc}): an installed header needs what a consumer lacks")
endif()
execute_process(COMMAND "${WORK_DIR}/build/consumer" RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "the consumer ran with exit code ${rc}")
endif()

# The installed CLI, run from a folder that is neither the source nor the build tree.
set(cli "${prefix}/bin/camreloc")
set(elsewhere "${WORK_DIR}/elsewhere")
file(MAKE_DIRECTORY "${elsewhere}")
execute_process(COMMAND "${cli}" --version WORKING_DIRECTORY "${elsewhere}"
  RESULT_VARIABLE rc OUTPUT_VARIABLE version ERROR_VARIABLE err)
if(NOT rc EQUAL 0 OR NOT version MATCHES "git_commit: ")
  message(FATAL_ERROR "installed camreloc --version failed (${rc}): ${version}${err}")
endif()
if(LEARNED)
  # One 32-beam scan and a 640x192 camera: a query the learned matcher localizes in seconds.
  file(WRITE "${elsewhere}/scene.json" [=[
{"seed": 3, "trajectory": {"num_scans": 1, "turns": "S"},
 "lidar": {"num_beams": 32, "horizontal_resolution_deg": 0.4},
 "camera": {"model": "pinhole", "width": 640, "height": 192, "fx": 372.0, "fy": 372.0,
            "cx": 319.5, "cy": 95.5}}
]=])
  execute_process(COMMAND "${cli}" --quiet synth --config scene.json --out scene
    WORKING_DIRECTORY "${elsewhere}" RESULT_VARIABLE rc OUTPUT_QUIET ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "installed camreloc synth failed (${rc}): ${err}")
  endif()
  # Exit 0 (localized) or 3 (no verified pose) both mean the weights were found and ran. One
  # hypothesis, no fallback: a few forward passes.
  execute_process(COMMAND "${cli}" localize --dataset scene --prior-from-dataset
    --perturb-yaw 2 --perturb-shift 0.3 --matcher learned --yaw-hypotheses 0
    --fallback-hypotheses 0 --out result -j 2 --quiet
    WORKING_DIRECTORY "${elsewhere}" RESULT_VARIABLE rc OUTPUT_QUIET ERROR_VARIABLE err)
  if(NOT (rc EQUAL 0 OR rc EQUAL 3))
    message(FATAL_ERROR "installed camreloc localize --matcher learned failed (${rc}): ${err}")
  endif()
  file(READ "${elsewhere}/result/result.json" result)
  string(JSON model GET "${result}" model)
  string(JSON matches GET "${result}" num_matches)
  get_filename_component(real_prefix "${prefix}" REALPATH)
  string(FIND "${model}" "${real_prefix}/" at)
  if(NOT at EQUAL 0)
    message(FATAL_ERROR "the installed CLI used weights outside its install: ${model}")
  endif()
  message(STATUS "installed CLI localized with ${model}: exit ${rc}, ${matches} matches")
endif()
message(STATUS "install check passed: ${prefix}")
