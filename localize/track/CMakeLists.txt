camreloc_add_library(camreloc_track track
  tracker.cc
)
target_link_libraries(camreloc_track PUBLIC camreloc_localize PRIVATE opencv_imgproc)
camreloc_install_headers(tracker.h)
