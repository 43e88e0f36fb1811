# The eval harness: protocols' pose priors, per-sample runs, metrics, summary.json / summary.md;
# the self-contained HTML run reports (report.h, on html_page.h and svg_plot.h).
camreloc_add_library(camreloc_eval eval
  pose_perturbation.cc
  evaluation.cc
  localize_list.cc
  verdict_fit.cc
  html_page.cc
  svg_plot.cc
  report.cc
)
target_link_libraries(camreloc_eval PUBLIC camreloc_localize
  PRIVATE opencv_imgcodecs opencv_imgproc nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX)
camreloc_install_headers(pose_perturbation.h evaluation.h verdict_fit.h html_page.h svg_plot.h
  report.h report_parts.h localize_list.h)
