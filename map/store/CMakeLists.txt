# The tiled, georeferenced map store: tiles, georeference, dynamic-object carving, posed scans.
camreloc_add_library(camreloc_map_store map_store
  georeference.cc
  tiled_map.cc
  free_space_carver.cc
  posed_scans.cc
  pose_refinement.cc
  scan_agreement.cc
)
target_link_libraries(camreloc_map_store PUBLIC camreloc_map_io
  PRIVATE ${OCTOMAP_LIBRARIES} ${GeographicLib_LIBRARIES} ${PCL_LIBRARIES} yaml-cpp
  OpenMP::OpenMP_CXX)
target_include_directories(camreloc_map_store SYSTEM PRIVATE ${OCTOMAP_INCLUDE_DIRS}
  ${GeographicLib_INCLUDE_DIRS} ${PCL_INCLUDE_DIRS})
camreloc_install_headers(georeference.h tiled_map.h free_space_carver.h posed_scans.h
  pose_refinement.h scan_agreement.h)
target_compile_definitions(camreloc_map_store PRIVATE ${PCL_DEFINITIONS})
