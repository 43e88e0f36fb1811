# Readers and writers: scans, the frames JSON and one file per data set layout.
# Private headers (not installed): io_common.h and layouts.h (the layout readers' internals) and
# json_fields.h (the JSON field reader, also used by map/synthetic; it includes nlohmann/json).
camreloc_add_library(camreloc_map_io map_io
  atomic_file.cc
  scan_io.cc
  io_common.cc
  json_fields.cc
  frames_io.cc
  frames_json.cc
  kitti_layouts.cc
  opencalib_layout.cc
  dgp_layout.cc
  sustech_layout.cc
  rellis_layout.cc
  noob_calibration_layout.cc
)
target_link_libraries(camreloc_map_io PUBLIC camreloc_map_core
  PRIVATE opencv_imgcodecs ${PCL_LIBRARIES} nlohmann_json::nlohmann_json yaml-cpp)
target_include_directories(camreloc_map_io SYSTEM PRIVATE ${PCL_INCLUDE_DIRS})
target_compile_definitions(camreloc_map_io PRIVATE ${PCL_DEFINITIONS})
camreloc_install_headers(atomic_file.h scan_io.h frames_io.h)
