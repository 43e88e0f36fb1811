camreloc_add_library(camreloc_track track
  tracker.cc
  track_report.cc
)
target_link_libraries(camreloc_track PUBLIC camreloc_eval camreloc_localize PRIVATE opencv_imgproc)
camreloc_install_headers(tracker.h track_report.h)
