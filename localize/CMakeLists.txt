# localize/: the localizer pipeline, EPnP + RANSAC (pnp), the matcher interface and factory, pose
# metrics (camreloc::localize, with the built-in matchers of localize/matchers compiled in);
# localize/eval: the benchmark harness (camreloc::eval); localize/learned: the learned matcher,
# its training data and its training library.
add_subdirectory(matchers)

camreloc_add_library(camreloc_localize localize
  pose_metrics.cc
  pnp.cc
  matcher.cc
  verdict.cc
  localizer.cc
  trajectory_prior.cc
  result_pictures.cc
  $<TARGET_OBJECTS:camreloc_matchers>
)
target_link_libraries(camreloc_localize PUBLIC camreloc_map
  PRIVATE opencv_calib3d opencv_features2d opencv_imgproc nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX)
camreloc_install_headers(pose_metrics.h pnp.h matcher.h verdict.h localizer.h result_pictures.h
  statistics.h trajectory_prior.h)

add_subdirectory(eval)
add_subdirectory(calib)
add_subdirectory(track)
add_subdirectory(survey)
add_subdirectory(learned)
