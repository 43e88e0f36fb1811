# The synthetic world: procedural street, LiDAR and camera simulation with exact ground truth.
camreloc_add_library(camreloc_synthetic synthetic
  synthetic_scene.cc
  synthetic_sensors.cc
  synthetic_dataset.cc
)
# The config reader uses map/io's private json_fields.h (in-tree only: it includes nlohmann/json,
# and its functions come from camreloc_map_io).
target_link_libraries(camreloc_synthetic PUBLIC camreloc_map
  PRIVATE camreloc_map_io opencv_imgproc opencv_imgcodecs nlohmann_json::nlohmann_json
  OpenMP::OpenMP_CXX)
camreloc_install_headers(synthetic_scene.h synthetic_sensors.h synthetic_dataset.h)
