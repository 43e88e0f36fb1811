# ctest install/consumer: installs the build tree into a fresh prefix, then configures, builds and
# runs tests/install as an outside project would. Variables: BUILD_DIR, SOURCE_DIR, WORK_DIR, LIBS.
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
message(STATUS "install check passed: ${prefix}")
