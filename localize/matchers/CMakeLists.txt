# The built-in matchers (dense, sift), each with its own options struct; compiled into
# camreloc::localize, whose matcher registry seeds itself with them (builtin_matchers.h, private).
add_library(camreloc_matchers OBJECT
  dense_matcher.cc
  template_correlation.cc
  sift_matcher.cc
  builtin_matchers.cc
)
camreloc_configure_target(camreloc_matchers)
target_include_directories(camreloc_matchers PRIVATE ${PROJECT_SOURCE_DIR})
target_link_libraries(camreloc_matchers PRIVATE camreloc_map opencv_features2d opencv_imgproc
  OpenMP::OpenMP_CXX)
camreloc_install_headers(dense_matcher.h sift_matcher.h)
