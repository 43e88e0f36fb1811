# map/: the types every layer shares (points, cameras); sub-folders io, store, render make up
# camreloc::map; map/synthetic is its own library, linked by the CLI, the tests and the training
# data, never by camreloc::map.
camreloc_add_library(camreloc_map_core map_core point_cloud.cc camera.cc rigid_transform.cc
  camera_pose_ypr.cc lidar_beams.cc)
target_link_libraries(camreloc_map_core PUBLIC Eigen3::Eigen opencv_core)
target_include_directories(camreloc_map_core SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
camreloc_install_headers(point_cloud.h camera.h rigid_transform.h camera_pose_ypr.h lidar_beams.h)

add_subdirectory(io)
add_subdirectory(store)
add_subdirectory(render)
add_subdirectory(synthetic)

add_library(camreloc_map INTERFACE)
add_library(camreloc::map ALIAS camreloc_map)
set_target_properties(camreloc_map PROPERTIES EXPORT_NAME map)
target_link_libraries(camreloc_map INTERFACE camreloc_map_core camreloc_map_io camreloc_map_store
  camreloc_map_render)
set_property(GLOBAL APPEND PROPERTY CAMRELOC_INSTALL_LIBS camreloc_map)
