camreloc_add_library(camreloc_survey survey
  survey.cc
  survey_eval.cc
)
target_link_libraries(camreloc_survey PUBLIC camreloc_localize
  PRIVATE opencv_imgproc nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX)
camreloc_install_headers(survey.h survey_eval.h)
