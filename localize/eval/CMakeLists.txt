# The eval harness: protocols' pose priors, per-sample runs, metrics, summary.json / summary.md.
camreloc_add_library(camreloc_eval eval
  pose_perturbation.cc
  evaluation.cc
  verdict_fit.cc
)
target_link_libraries(camreloc_eval PUBLIC camreloc_localize
  PRIVATE opencv_imgcodecs opencv_imgproc nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX)
camreloc_install_headers(pose_perturbation.h evaluation.h verdict_fit.h)
