// Virtual camera views of an intensity map: what a camera at cam_from_map would see.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <memory>
#include <opencv2/core.hpp>
#include <vector>

#include "map/camera.h"
#include "map/point_cloud.h"

namespace camreloc {

// Instruction set of the projection and splat loops. All kernels give bit-identical images; kAuto
// picks the widest this CPU supports (the others exist for tests and benchmarks). kAvx512 needs
// AVX-512F; both SIMD kernels exist only in x86-64 builds.
enum class RenderKernel { kAuto, kScalar, kAvx2, kAvx512 };
bool RenderKernelSupported(RenderKernel kernel);  // kAuto and kScalar always are
const char* RenderKernelName(RenderKernel kernel);
// The kernel `kernel` stands for: kAuto -> the widest this CPU supports, others themselves.
RenderKernel ResolveRenderKernel(RenderKernel kernel);

struct RenderOptions {
  double min_depth_m = 0.5;
  double max_depth_m = 150.0;
  // Depth-dependent splat: a point at depth d covers a square of half-size
  //   r = round(0.5 * fx * surface_spacing_m / d), clamped to [0, max_splat_radius_px],
  // so dense near surfaces close up (and hide what lies behind them) while far points stay single
  // pixels. surface_spacing_m ~ the map's voxel size or the scan's point spacing at 1 m.
  double surface_spacing_m = 0.1;
  int max_splat_radius_px = 4;
  // Nearest-neighbour fill of pixels without a point (for lifting matches to 3D). Pixels farther
  // than max_fill_distance_px from any measured pixel stay empty.
  bool fill_holes = true;
  double max_fill_distance_px = 50.0;
  RenderKernel kernel = RenderKernel::kAuto;  // Check() rejects one this CPU lacks
  void Check() const;                         // throws std::invalid_argument naming the bad field
};

// A rendered view. All images are camera.height x camera.width.
struct RenderedView {
  Camera camera;
  Eigen::Isometry3d cam_from_map = Eigen::Isometry3d::Identity();
  cv::Mat intensity;  // CV_32F, normalized intensity of the visible point, 0 where none
  cv::Mat depth;      // CV_32F, z in the camera frame (m), 0 where no point
  cv::Mat index;      // CV_32S, index of the visible point (see Render), -1 where none
  // Filled only when RenderOptions::fill_holes: depth and point index of the nearest measured
  // pixel (0 / -1 beyond max_fill_distance_px), and the mask of measured (255) vs filled (0).
  cv::Mat filled_depth;                // CV_32F
  cv::Mat filled_index;                // CV_32S
  cv::Mat measured_mask;               // CV_8U
  std::size_t num_points_in_view = 0;  // points that project inside the image (before z-test)

  cv::Mat Intensity8U() const;  // intensity * 255, CV_8U
  // 3D point (map frame) behind pixel (u, v) through the measured index or, when allow_filled, the
  // nearest measured pixel (filled_index if computed, else a search within 50 px); false if none.
  // *filled (may be null) tells whether the fallback was used.
  bool PointAt(int u, int v, bool allow_filled, Eigen::Vector3f* p_in_map, bool* filled) const;

  // Clouds the indices refer to (shared, not copied).
  std::vector<std::shared_ptr<const PointCloud>> clouds;
  std::vector<std::size_t> cloud_offsets;  // global index of each cloud's first point
};

// Renders the points of `clouds` (all in the map frame) into `camera` at `cam_from_map`. Point
// indices are global: cloud k's point j has index cloud_offsets[k] + j, in the order given.
// Z-buffered with depth-dependent splats; points hidden behind nearer surfaces are suppressed.
RenderedView Render(const RenderOptions& options, const Camera& camera,
                    const Eigen::Isometry3d& cam_from_map,
                    const std::vector<std::shared_ptr<const PointCloud>>& clouds);

// Same, reusing the buffers of `view` (no allocation when the image size is unchanged).
void Render(const RenderOptions& options, const Camera& camera,
            const Eigen::Isometry3d& cam_from_map,
            const std::vector<std::shared_ptr<const PointCloud>>& clouds, RenderedView* view);

// Nearest-neighbour hole fill of a view rendered without it (sets filled_* and measured_mask).
void FillHoles(const RenderOptions& options, RenderedView* view);

// Colour-mapped depth (TURBO, near = red), black where empty; for pictures only.
cv::Mat ColorizeDepth(const cv::Mat& depth_m, double max_depth_m);
// The view's points drawn on `image` (BGR or gray), coloured by depth; for pictures only.
cv::Mat DrawOverlay(const RenderedView& view, const cv::Mat& image, double max_depth_m);

}  // namespace camreloc
