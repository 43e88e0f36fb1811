# The learned matcher (LibTorch private to it), its training data and its training library.
# Torch-free pieces: pair shards (read by the trainer, so no OpenCV/PCL), geometric ground truth and
# pair generation (the `camreloc pairs` command).
add_library(camreloc_shard_io OBJECT pair_shard.cc)
camreloc_configure_target(camreloc_shard_io)
target_include_directories(camreloc_shard_io PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
target_link_libraries(camreloc_shard_io PRIVATE nlohmann_json::nlohmann_json)

camreloc_add_library(camreloc_learned_data learned_data
  learned_ground_truth.cc
  pair_generator.cc
  $<TARGET_OBJECTS:camreloc_shard_io>
)
target_link_libraries(camreloc_learned_data PUBLIC camreloc_localize camreloc_synthetic
  PRIVATE opencv_imgproc opencv_imgcodecs nlohmann_json::nlohmann_json)
camreloc_install_headers(learned_ground_truth.h pair_generator.h pair_shard.h)

if(CAMRELOC_WITH_TORCH AND Torch_FOUND)
  # The network, losses and weights IO (one compile), shared by the matcher and the trainer.
  add_library(camreloc_learned_core OBJECT learned_model.cc)
  camreloc_configure_target(camreloc_learned_core)
  target_include_directories(camreloc_learned_core PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
  target_link_libraries(camreloc_learned_core PRIVATE torch nlohmann_json::nlohmann_json)

  add_library(camreloc_learned SHARED learned_matcher.cc $<TARGET_OBJECTS:camreloc_learned_core>)
  add_library(camreloc::learned ALIAS camreloc_learned)
  set_target_properties(camreloc_learned PROPERTIES EXPORT_NAME learned INSTALL_RPATH "$ORIGIN")
  camreloc_configure_target(camreloc_learned)
  target_include_directories(camreloc_learned PUBLIC
    $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/camreloc>)
  target_link_libraries(camreloc_learned PUBLIC camreloc_localize
    PRIVATE torch opencv_imgproc nlohmann_json::nlohmann_json)
  set_property(GLOBAL APPEND PROPERTY CAMRELOC_INSTALL_LIBS camreloc_learned)
  # learned_model.h is private (it includes <torch/torch.h>): not installed.
  camreloc_install_headers(learned_matcher.h)

  # The trainer's library (samples, losses, validation, the training loop, finalize, bench): LibTorch
  # and the shard reader only, no PCL/OpenCV, so camreloc_train runs wherever LibTorch runs.
  # training.h includes <torch/torch.h>: private, not installed.
  add_library(camreloc_training STATIC training.cc $<TARGET_OBJECTS:camreloc_learned_core>
    $<TARGET_OBJECTS:camreloc_shard_io>)
  add_library(camreloc::training ALIAS camreloc_training)
  camreloc_configure_target(camreloc_training)
  target_include_directories(camreloc_training PUBLIC $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>)
  target_link_libraries(camreloc_training PUBLIC torch nlohmann_json::nlohmann_json)
endif()
