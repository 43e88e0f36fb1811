# Virtual views: z-buffered splat rendering (scalar, AVX2, AVX-512 kernels) and frame views.
camreloc_add_library(camreloc_map_render map_render
  renderer.cc
  frame_view.cc
  intensity_normalization.cc
)
target_link_libraries(camreloc_map_render PUBLIC camreloc_map_core camreloc_map_io camreloc_map_store
  PRIVATE opencv_imgproc OpenMP::OpenMP_CXX)
# The renderer's scalar and SIMD kernels agree bit for bit only without fused multiply-adds.
set_source_files_properties(renderer.cc PROPERTIES COMPILE_OPTIONS -ffp-contract=off)
camreloc_install_headers(renderer.h frame_view.h intensity_normalization.h)
