camreloc_add_library(camreloc_survey survey
  survey.cc
)
target_link_libraries(camreloc_survey PUBLIC camreloc_localize PRIVATE opencv_imgproc OpenMP::OpenMP_CXX)
camreloc_install_headers(survey.h)
