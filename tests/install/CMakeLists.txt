# A consumer of an installed camreloc: find_package(camreloc), one translation unit that includes
# every installed header, linked against every exported library. It must compile without
# LibTorch's headers (none is searched for here). Configured by check_install.cmake.
cmake_minimum_required(VERSION 3.18)
project(camreloc_consumer LANGUAGES C CXX)
find_package(camreloc REQUIRED CONFIG)

file(GLOB_RECURSE headers RELATIVE "${CAMRELOC_INCLUDE_ROOT}" "${CAMRELOC_INCLUDE_ROOT}/*.h")
list(LENGTH headers count)
if(count EQUAL 0)
  message(FATAL_ERROR "no headers installed under ${CAMRELOC_INCLUDE_ROOT}")
endif()
set(source "// generated: every installed camreloc header\n")
foreach(header ${headers})
  string(APPEND source "#include \"${header}\"\n")
endforeach()
string(APPEND source "int main() { camreloc::Camera c = camreloc::Camera::Pinhole(4, 4, 1, 1, 1.5, 1.5);\n")
string(APPEND source "  return camreloc::IsMatcherTypeAvailable(\"dense\") && c.width == 4 ? 0 : 1; }\n")
file(WRITE "${CMAKE_BINARY_DIR}/all_headers.cc" "${source}")
message(STATUS "camreloc consumer: ${count} installed headers")

add_executable(consumer "${CMAKE_BINARY_DIR}/all_headers.cc")
target_compile_features(consumer PRIVATE cxx_std_17)
target_link_libraries(consumer PRIVATE ${CAMRELOC_CONSUMER_LIBS})
