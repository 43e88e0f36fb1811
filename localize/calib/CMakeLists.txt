camreloc_add_library(camreloc_calib calib
  calibration.cc
  calibration_io.cc
  calibration_eval.cc
  calibration_report.cc
  edge_alignment.cc
)
target_link_libraries(camreloc_calib PUBLIC camreloc_eval camreloc_localize
  PRIVATE nlohmann_json::nlohmann_json opencv_imgproc)
camreloc_install_headers(calibration.h calibration_io.h calibration_eval.h
  calibration_report.h edge_alignment.h)
