#include "map/renderer.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace camreloc {
namespace {

// Per-point projection for one camera model; Distort() is the only model-dependent step.
struct Projector {
  const Camera& camera;
  bool pinhole;
  inline bool operator()(const Eigen::Vector3f& p, float* u, float* v) const {
    if (pinhole) {
      const float inv_z = 1.0f / p.z();
      *u = static_cast<float>(camera.fx) * p.x() * inv_z + static_cast<float>(camera.cx);
      *v = static_cast<float>(camera.fy) * p.y() * inv_z + static_cast<float>(camera.cy);
      return true;
    }
    Eigen::Vector2d uv;
    if (!camera.Project(p.cast<double>(), &uv)) return false;
    *u = static_cast<float>(uv.x());
    *v = static_cast<float>(uv.y());
    return std::isfinite(*u) && std::isfinite(*v);
  }
};

// Frame buffers of one view, written in place. depth == 0 marks an empty pixel.
//
// Depths are compared as the bit patterns of positive floats, which order like the values, with
// one unsigned test: `bits(d) - 1 >= bits(z)` holds when the pixel is empty (0 - 1 wraps to the
// largest value) or farther than z (every stored depth is > min_depth_m > 0).
struct Target {
  float* depth;
  float* intensity;
  int32_t* index;
  int width, height;

  static inline uint32_t Bits(float f) {
    uint32_t b;
    std::memcpy(&b, &f, sizeof(b));
    return b;
  }
  inline void Write(int pixel, float z, float i, int32_t idx) {
    if (Bits(depth[pixel]) - 1u >= Bits(z)) {
      depth[pixel] = z;
      intensity[pixel] = i;
      index[pixel] = idx;
    }
  }
  // A square splat. Skipped when its centre already shows a point of the same surface (depth within
  // kSameSurface) or a nearer one: that surface was splatted already, or it hides this point. This
  // keeps dense clouds from re-painting the same pixels many times; every pixel still shows the
  // nearest of the splats drawn over it.
  static constexpr float kSameSurface = 1.02f;
  inline void Splat(int u, int v, int r, float z, float i, int32_t idx) {
    const float d = depth[v * width + u];
    if (d != 0.0f && d <= z * kSameSurface) return;
    const int v0 = std::max(v - r, 0), v1 = std::min(v + r, height - 1);
    const int u0 = std::max(u - r, 0), u1 = std::min(u + r, width - 1);
    const uint32_t z_bits = Bits(z);
    for (int y = v0; y <= v1; ++y) {
      float* __restrict drow = depth + y * width;
      float* __restrict irow = intensity + y * width;
      int32_t* __restrict xrow = index + y * width;
      for (int x = u0; x <= u1; ++x) {
        const bool nearer = Bits(drow[x]) - 1u >= z_bits;
        drow[x] = nearer ? z : drow[x];
        irow[x] = nearer ? i : irow[x];
        xrow[x] = nearer ? idx : xrow[x];
      }
    }
  }
};

std::size_t RenderCloud(const RenderOptions& options, const Projector& project,
                        const Eigen::Isometry3f& cam_from_map, const PointCloud& cloud,
                        std::size_t offset, Target* target) {
  const Eigen::Matrix3f R = cam_from_map.linear();
  const Eigen::Vector3f t = cam_from_map.translation();
  const float min_z = static_cast<float>(options.min_depth_m);
  const float max_z = static_cast<float>(options.max_depth_m);
  const float splat_num = static_cast<float>(0.5 * project.camera.fx * options.surface_spacing_m);
  const int max_r = options.max_splat_radius_px;
  const float max_u = target->width - 0.5f, max_v = target->height - 0.5f;
  std::size_t in_view = 0;
  const std::size_t n = cloud.size();
  for (std::size_t j = 0; j < n; ++j) {
    const Eigen::Vector3f p = R * cloud.points[j] + t;
    if (!(p.z() > min_z && p.z() < max_z)) continue;
    float u, v;
    if (!project(p, &u, &v)) continue;
    if (!(u >= -0.5f && v >= -0.5f && u < max_u && v < max_v)) continue;
    ++in_view;
    const int iu = static_cast<int>(u + 0.5f), iv = static_cast<int>(v + 0.5f);
    const int r = std::min(max_r, static_cast<int>(splat_num / p.z() + 0.5f));
    const int32_t idx = static_cast<int32_t>(offset + j);
    if (r == 0) {
      target->Write(iv * target->width + iu, p.z(), cloud.intensity[j], idx);
    } else {
      target->Splat(iu, iv, r, p.z(), cloud.intensity[j], idx);
    }
  }
  return in_view;
}

// Nearest measured pixel to (u, v) within max_dist_px by a square-ring search; -1 if none.
int NearestMeasuredPixel(const cv::Mat& index, int u, int v, int max_dist_px) {
  int best = -1;
  long best_d2 = static_cast<long>(max_dist_px) * max_dist_px + 1;
  for (int r = 0; r <= max_dist_px; ++r) {
    if (static_cast<long>(r) * r >= best_d2) break;  // ring r cannot beat the best found
    const int y0 = v - r, y1 = v + r, x0 = u - r, x1 = u + r;
    for (int y = std::max(y0, 0); y <= std::min(y1, index.rows - 1); ++y) {
      const int32_t* row = index.ptr<int32_t>(y);
      const bool edge_row = (y == y0 || y == y1);
      const int step = edge_row ? 1 : std::max(1, x1 - x0);
      for (int x = x0; x <= x1; x += step) {
        if (x < 0 || x >= index.cols || row[x] < 0) continue;
        const long d2 = static_cast<long>(x - u) * (x - u) + static_cast<long>(y - v) * (y - v);
        if (d2 < best_d2) {
          best_d2 = d2;
          best = y * index.cols + x;
        }
      }
    }
  }
  return best;
}

}  // namespace

void RenderOptions::Check() const {
  if (!(min_depth_m > 0.0)) throw std::invalid_argument("RenderOptions.min_depth_m must be > 0");
  if (!(max_depth_m > min_depth_m)) {
    throw std::invalid_argument("RenderOptions.max_depth_m must exceed min_depth_m");
  }
  if (!(surface_spacing_m >= 0.0)) {
    throw std::invalid_argument("RenderOptions.surface_spacing_m must be >= 0");
  }
  if (max_splat_radius_px < 0 || max_splat_radius_px > 32) {
    throw std::invalid_argument("RenderOptions.max_splat_radius_px must be in [0, 32]");
  }
  if (!(max_fill_distance_px >= 0.0)) {
    throw std::invalid_argument("RenderOptions.max_fill_distance_px must be >= 0");
  }
}

void Render(const RenderOptions& options, const Camera& camera,
            const Eigen::Isometry3d& cam_from_map,
            const std::vector<std::shared_ptr<const PointCloud>>& clouds, RenderedView* view) {
  options.Check();
  camera.Check();
  if (!cam_from_map.matrix().allFinite()) {
    throw std::invalid_argument("Render: cam_from_map has non-finite entries");
  }
  view->camera = camera;
  view->cam_from_map = cam_from_map;
  view->clouds = clouds;
  view->cloud_offsets.clear();
  view->depth.create(camera.height, camera.width, CV_32F);
  view->intensity.create(camera.height, camera.width, CV_32F);
  view->index.create(camera.height, camera.width, CV_32S);
  view->depth.setTo(0.0f);
  view->intensity.setTo(0.0f);
  view->index.setTo(-1);
  Target target{view->depth.ptr<float>(), view->intensity.ptr<float>(), view->index.ptr<int32_t>(),
                camera.width, camera.height};
  const Projector project{camera, camera.model == CameraModel::kPinhole};
  const Eigen::Isometry3f cam_from_map_f = cam_from_map.cast<float>();
  std::size_t offset = 0;
  view->num_points_in_view = 0;
  for (const auto& cloud : clouds) {
    if (!cloud) throw std::invalid_argument("Render: null cloud");
    if (offset + cloud->size() > static_cast<std::size_t>(INT32_MAX)) {
      throw std::invalid_argument("Render: more than 2^31 points in one view");
    }
    view->cloud_offsets.push_back(offset);
    view->num_points_in_view +=
        RenderCloud(options, project, cam_from_map_f, *cloud, offset, &target);
    offset += cloud->size();
  }
  if (options.fill_holes) {
    FillHoles(options, view);
  } else {
    view->filled_depth.release();
    view->filled_index.release();
    view->measured_mask.release();
  }
}

RenderedView Render(const RenderOptions& options, const Camera& camera,
                    const Eigen::Isometry3d& cam_from_map,
                    const std::vector<std::shared_ptr<const PointCloud>>& clouds) {
  RenderedView view;
  Render(options, camera, cam_from_map, clouds, &view);
  return view;
}

void FillHoles(const RenderOptions& options, RenderedView* view) {
  const cv::Mat& index = view->index;
  view->measured_mask = (index >= 0);  // CV_8U, 255 where measured
  // distanceTransform with DIST_LABEL_PIXEL: each zero pixel (here: measured) gets its own label,
  // assigned in raster order starting at 1; every pixel receives the label of its nearest one.
  cv::Mat not_measured = (index < 0);
  cv::Mat dist, labels;
  cv::distanceTransform(not_measured, dist, labels, cv::DIST_L2, cv::DIST_MASK_5,
                        cv::DIST_LABEL_PIXEL);
  std::vector<int> pixel_of_label(1, -1);
  pixel_of_label.reserve(static_cast<std::size_t>(cv::countNonZero(view->measured_mask)) + 1);
  for (int y = 0; y < index.rows; ++y) {
    const int32_t* row = index.ptr<int32_t>(y);
    for (int x = 0; x < index.cols; ++x) {
      if (row[x] >= 0) pixel_of_label.push_back(y * index.cols + x);
    }
  }
  view->filled_depth.create(index.size(), CV_32F);
  view->filled_index.create(index.size(), CV_32S);
  const float max_d = static_cast<float>(options.max_fill_distance_px);
  const float* depth = view->depth.ptr<float>();
  const int32_t* idx = index.ptr<int32_t>();
  for (int y = 0; y < index.rows; ++y) {
    const int* lab = labels.ptr<int>(y);
    const float* dd = dist.ptr<float>(y);
    float* fd = view->filled_depth.ptr<float>(y);
    int32_t* fi = view->filled_index.ptr<int32_t>(y);
    for (int x = 0; x < index.cols; ++x) {
      const int l = lab[x];
      const int src =
          (l > 0 && l < static_cast<int>(pixel_of_label.size())) ? pixel_of_label[l] : -1;
      if (src < 0 || dd[x] > max_d) {
        fd[x] = 0.0f;
        fi[x] = -1;
      } else {
        fd[x] = depth[src];
        fi[x] = idx[src];
      }
    }
  }
}

cv::Mat RenderedView::Intensity8U() const {
  cv::Mat out;
  intensity.convertTo(out, CV_8U, 255.0);
  return out;
}

bool RenderedView::PointAt(int u, int v, bool allow_filled, Eigen::Vector3f* p_in_map,
                           bool* filled) const {
  if (u < 0 || v < 0 || u >= index.cols || v >= index.rows) return false;
  int32_t i = index.at<int32_t>(v, u);
  bool used_fill = false;
  if (i < 0 && allow_filled) {
    if (!filled_index.empty()) {
      i = filled_index.at<int32_t>(v, u);
    } else {
      const int pixel = NearestMeasuredPixel(index, u, v, 50);
      if (pixel >= 0) i = index.ptr<int32_t>()[pixel];
    }
    used_fill = i >= 0;
  }
  if (i < 0) return false;
  const auto it =
      std::upper_bound(cloud_offsets.begin(), cloud_offsets.end(), static_cast<std::size_t>(i));
  const std::size_t k = static_cast<std::size_t>(it - cloud_offsets.begin()) - 1;
  *p_in_map = clouds[k]->points[static_cast<std::size_t>(i) - cloud_offsets[k]];
  if (filled) *filled = used_fill;
  return true;
}

cv::Mat ColorizeDepth(const cv::Mat& depth_m, double max_depth_m) {
  cv::Mat scaled;
  // Near = red: invert so that small depth maps to the top of the TURBO colour map.
  depth_m.convertTo(scaled, CV_8U, -255.0 / max_depth_m, 255.0);
  cv::Mat colour;
  cv::applyColorMap(scaled, colour, cv::COLORMAP_TURBO);
  colour.setTo(cv::Scalar::all(0), depth_m <= 0.0f);
  return colour;
}

cv::Mat DrawOverlay(const RenderedView& view, const cv::Mat& image, double max_depth_m) {
  cv::Mat out;
  if (image.channels() == 1) {
    cv::cvtColor(image, out, cv::COLOR_GRAY2BGR);
  } else {
    out = image.clone();
  }
  if (out.depth() != CV_8U) out.convertTo(out, CV_8U);
  const cv::Mat colour = ColorizeDepth(view.depth, max_depth_m);
  // Points blended over the image (60 % colour) so both stay visible.
  for (int y = 0; y < view.depth.rows && y < out.rows; ++y) {
    const float* d = view.depth.ptr<float>(y);
    for (int x = 0; x < view.depth.cols && x < out.cols; ++x) {
      if (d[x] <= 0.0f) continue;
      cv::Vec3b& px = out.at<cv::Vec3b>(y, x);
      const cv::Vec3b c = colour.at<cv::Vec3b>(y, x);
      for (int k = 0; k < 3; ++k) px[k] = static_cast<uint8_t>((2 * px[k] + 3 * c[k]) / 5);
    }
  }
  return out;
}

}  // namespace camreloc
