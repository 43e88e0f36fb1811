#include "map/render/renderer.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <opencv2/imgproc.hpp>
#include <stdexcept>
#include <string>

#if defined(__GNUC__) && defined(__x86_64__)
#define CAMRELOC_X86_KERNELS 1
#include <immintrin.h>
#else
#define CAMRELOC_X86_KERNELS 0
#endif

namespace camreloc {
namespace {

// A point that projects into the image, ready to draw: pixel (u, v), splat half-size r.
struct ProjectedPoint {
  int32_t u, v, r;
  float z, intensity;
  int32_t index;
};

// The in-view points of a render, in cloud order, as a structure of arrays: the SIMD projections
// append up to 16 at a time with full-width stores and the AVX-512 drawing loads 32 from any
// point, hence the slack.
class ProjectedPoints {
 public:
  static constexpr std::size_t kSlack = 32;
  // Empties the list and makes room for n points (no allocation once it has been that large).
  void Reset(std::size_t n) {
    size_ = 0;
    if (u.size() >= n + kSlack) return;
    for (auto* a : {&u, &v, &r, &index}) a->resize(n + kSlack);
    for (auto* a : {&z, &intensity}) a->resize(n + kSlack);
  }
  std::size_t size() const { return size_; }
  void Push(const ProjectedPoint& p) {
    u[size_] = p.u;
    v[size_] = p.v;
    r[size_] = p.r;
    z[size_] = p.z;
    intensity[size_] = p.intensity;
    index[size_] = p.index;
    ++size_;
  }
  // Raw read-only arrays: what the drawing loops use (by value, see DrawScalar).
  struct Arrays {
    const int32_t *u, *v, *r, *index;
    const float *z, *intensity;
    std::size_t size;
    ProjectedPoint operator[](std::size_t k) const {
      return {u[k], v[k], r[k], z[k], intensity[k], index[k]};
    }
  };
  Arrays arrays() const {
    return {u.data(), v.data(), r.data(), index.data(), z.data(), intensity.data(), size_};
  }
  // The SIMD projections store at data() + size() onwards, then commit n of them.
  void Commit(std::size_t n) { size_ += n; }

  std::vector<int32_t> u, v, r, index;
  std::vector<float> z, intensity;

 private:
  std::size_t size_ = 0;
};

// What every projection kernel needs of the view, in float.
struct ProjectionParams {
  float R[9], t[3];  // cam_from_map, row-major rotation
  float fx, fy, cx, cy;
  float min_z, max_z, max_u, max_v;
  float splat_num, max_r;  // splat half-size r = min(max_r, splat_num / z + 0.5), truncated
};

ProjectionParams MakeParams(const RenderOptions& options, const Camera& camera,
                            const Eigen::Isometry3f& cam_from_map) {
  ProjectionParams q;
  for (int i = 0; i < 3; ++i) {
    for (int k = 0; k < 3; ++k) q.R[3 * i + k] = cam_from_map.linear()(i, k);
    q.t[i] = cam_from_map.translation()(i);
  }
  q.fx = static_cast<float>(camera.fx);
  q.fy = static_cast<float>(camera.fy);
  q.cx = static_cast<float>(camera.cx);
  q.cy = static_cast<float>(camera.cy);
  q.min_z = static_cast<float>(options.min_depth_m);
  q.max_z = static_cast<float>(options.max_depth_m);
  q.max_u = camera.width - 0.5f;
  q.max_v = camera.height - 0.5f;
  q.splat_num = static_cast<float>(0.5 * camera.fx * options.surface_spacing_m);
  q.max_r = static_cast<float>(options.max_splat_radius_px);
  return q;
}

// The arithmetic every kernel does per point, in this order (so that all agree bit for bit; the
// file is compiled with -ffp-contract=off), which is also the order of Eigen's R * q + t, so the
// images are those of the earlier one-pass renderer: p_i = R_i0 x + (R_i1 y + R_i2 z) + t_i,
// u = fx * x * (1 / z) + cx. Returns false for points outside the depth range or the image.
inline bool InView(const ProjectionParams& q, float u, float v) {
  return u >= -0.5f && v >= -0.5f && u < q.max_u && v < q.max_v;
}
inline ProjectedPoint Rounded(const ProjectionParams& q, float u, float v, float z, float i,
                              int32_t index) {
  return {static_cast<int32_t>(u + 0.5f),
          static_cast<int32_t>(v + 0.5f),
          static_cast<int32_t>(std::min(q.max_r, q.splat_num / z + 0.5f)),
          z,
          i,
          index};
}
inline Eigen::Vector3f Transform(const ProjectionParams& q, const Eigen::Vector3f& m) {
  return {q.R[0] * m.x() + (q.R[1] * m.y() + q.R[2] * m.z()) + q.t[0],
          q.R[3] * m.x() + (q.R[4] * m.y() + q.R[5] * m.z()) + q.t[1],
          q.R[6] * m.x() + (q.R[7] * m.y() + q.R[8] * m.z()) + q.t[2]};
}

// Scalar projection of points [begin, end) of `cloud`, any camera model; writes like ProjectCloud.
void ProjectScalar(const ProjectionParams& q, const Camera& camera, const PointCloud& cloud,
                   std::size_t begin, std::size_t end, std::size_t offset, ProjectedPoints* out) {
  const bool pinhole = camera.model == CameraModel::kPinhole;
  for (std::size_t j = begin; j < end; ++j) {
    const Eigen::Vector3f p = Transform(q, cloud.points[j]);
    if (!(p.z() > q.min_z && p.z() < q.max_z)) continue;
    float u, v;
    if (pinhole) {
      const float inv_z = 1.0f / p.z();
      u = q.fx * p.x() * inv_z + q.cx;
      v = q.fy * p.y() * inv_z + q.cy;
    } else {
      Eigen::Vector2d uv;
      if (!camera.Project(p.cast<double>(), &uv)) continue;
      u = static_cast<float>(uv.x());
      v = static_cast<float>(uv.y());
      if (!std::isfinite(u) || !std::isfinite(v)) continue;
    }
    if (!InView(q, u, v)) continue;
    out->Push(Rounded(q, u, v, p.z(), cloud.intensity[j], static_cast<int32_t>(offset + j)));
  }
}

#if CAMRELOC_X86_KERNELS
// GCC 12's AVX-512 headers start some intrinsics from _mm512_undefined_*() and then warn about it.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
// Stores the lanes that `pack` (AVX2) or `mask` (AVX-512) selects, in order, at dst (and whatever
// follows them in the rest of the vector: the arrays have the slack for it).
template <typename T>
__attribute__((target("avx2"))) inline void StorePackedAvx2(T* dst, __m256i x, __m256i pack) {
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(dst), _mm256_permutevar8x32_epi32(x, pack));
}
template <typename T>
__attribute__((target("avx512f"))) inline void StorePackedAvx512(T* dst, __mmask16 mask,
                                                                 __m512i x) {
  _mm512_storeu_si512(dst, _mm512_maskz_compress_epi32(mask, x));
}

// Pinhole projection, 8 points per step. Points are stored x y z x y z ...: three loads, blends
// and one permute per coordinate give x0..x7, y0..y7, z0..z7. Projects points [begin, end) but
// the last (end - begin) % 8 and returns the first point not done.
__attribute__((target("avx2"))) std::size_t ProjectPinholeAvx2(const ProjectionParams& q,
                                                               const PointCloud& cloud,
                                                               std::size_t begin, std::size_t end,
                                                               std::size_t offset,
                                                               ProjectedPoints* out) {
  const std::size_t n = begin + (end - begin) / 8 * 8;
  const float* xyz = cloud.points.empty() ? nullptr : cloud.points[0].data();
  const __m256i perm_x = _mm256_setr_epi32(0, 3, 6, 1, 4, 7, 2, 5);
  const __m256i perm_y = _mm256_setr_epi32(1, 4, 7, 2, 5, 0, 3, 6);
  const __m256i perm_z = _mm256_setr_epi32(2, 5, 0, 3, 6, 1, 4, 7);
  __m256 R[9], t[3];
  for (int k = 0; k < 9; ++k) R[k] = _mm256_set1_ps(q.R[k]);
  for (int k = 0; k < 3; ++k) t[k] = _mm256_set1_ps(q.t[k]);
  const __m256 fx = _mm256_set1_ps(q.fx), fy = _mm256_set1_ps(q.fy);
  const __m256 cx = _mm256_set1_ps(q.cx), cy = _mm256_set1_ps(q.cy);
  const __m256 min_z = _mm256_set1_ps(q.min_z), max_z = _mm256_set1_ps(q.max_z);
  const __m256 max_u = _mm256_set1_ps(q.max_u), max_v = _mm256_set1_ps(q.max_v);
  const __m256 lo = _mm256_set1_ps(-0.5f), one = _mm256_set1_ps(1.0f), half = _mm256_set1_ps(0.5f);
  const __m256 splat_num = _mm256_set1_ps(q.splat_num), max_r = _mm256_set1_ps(q.max_r);
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  // compress[m]: the lanes set in m, in order (then zeros).
  static const std::array<std::array<uint8_t, 8>, 256> compress = [] {
    std::array<std::array<uint8_t, 8>, 256> table{};
    for (unsigned m = 0; m < 256; ++m) {
      int n = 0;
      for (uint8_t k = 0; k < 8; ++k) {
        if (m & (1u << k)) table[m][n++] = k;
      }
    }
    return table;
  }();
  for (std::size_t j = begin; j < n; j += 8) {
    const __m256 a = _mm256_loadu_ps(xyz + 3 * j);
    const __m256 b = _mm256_loadu_ps(xyz + 3 * j + 8);
    const __m256 c = _mm256_loadu_ps(xyz + 3 * j + 16);
    const __m256 mx =
        _mm256_permutevar8x32_ps(_mm256_blend_ps(_mm256_blend_ps(a, b, 0x92), c, 0x24), perm_x);
    const __m256 my =
        _mm256_permutevar8x32_ps(_mm256_blend_ps(_mm256_blend_ps(a, b, 0x24), c, 0x49), perm_y);
    const __m256 mz =
        _mm256_permutevar8x32_ps(_mm256_blend_ps(_mm256_blend_ps(a, b, 0x49), c, 0x92), perm_z);
    __m256 p[3];
    for (int i = 0; i < 3; ++i) {
      p[i] = _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(R[3 * i], mx),
                                         _mm256_add_ps(_mm256_mul_ps(R[3 * i + 1], my),
                                                       _mm256_mul_ps(R[3 * i + 2], mz))),
                           t[i]);
    }
    const __m256 in_depth = _mm256_and_ps(_mm256_cmp_ps(p[2], min_z, _CMP_GT_OQ),
                                          _mm256_cmp_ps(p[2], max_z, _CMP_LT_OQ));
    if (_mm256_movemask_ps(in_depth) == 0) continue;
    const __m256 inv_z = _mm256_div_ps(one, p[2]);
    const __m256 u = _mm256_add_ps(_mm256_mul_ps(_mm256_mul_ps(fx, p[0]), inv_z), cx);
    const __m256 v = _mm256_add_ps(_mm256_mul_ps(_mm256_mul_ps(fy, p[1]), inv_z), cy);
    const __m256 in_image = _mm256_and_ps(
        _mm256_and_ps(_mm256_cmp_ps(u, lo, _CMP_GE_OQ), _mm256_cmp_ps(v, lo, _CMP_GE_OQ)),
        _mm256_and_ps(_mm256_cmp_ps(u, max_u, _CMP_LT_OQ), _mm256_cmp_ps(v, max_v, _CMP_LT_OQ)));
    const unsigned mask =
        static_cast<unsigned>(_mm256_movemask_ps(_mm256_and_ps(in_depth, in_image)));
    if (mask == 0) continue;
    // Compress the in-view lanes to the front (one permute per array) and store all 8.
    const __m256i pack = _mm256_cvtepu8_epi32(
        _mm_loadl_epi64(reinterpret_cast<const __m128i*>(compress[mask].data())));
    const std::size_t at = out->size();
    StorePackedAvx2(out->u.data() + at, _mm256_cvttps_epi32(_mm256_add_ps(u, half)), pack);
    StorePackedAvx2(out->v.data() + at, _mm256_cvttps_epi32(_mm256_add_ps(v, half)), pack);
    StorePackedAvx2(out->r.data() + at,
                    _mm256_cvttps_epi32(
                        _mm256_min_ps(_mm256_add_ps(_mm256_div_ps(splat_num, p[2]), half), max_r)),
                    pack);
    StorePackedAvx2(out->z.data() + at, _mm256_castps_si256(p[2]), pack);
    StorePackedAvx2(out->intensity.data() + at,
                    _mm256_castps_si256(_mm256_loadu_ps(cloud.intensity.data() + j)), pack);
    StorePackedAvx2(out->index.data() + at,
                    _mm256_add_epi32(_mm256_set1_epi32(static_cast<int32_t>(offset + j)), lane),
                    pack);
    out->Commit(static_cast<std::size_t>(__builtin_popcount(mask)));
  }
  return n;
}

// The same, 16 points per step: two-source permutes gather each coordinate from the three loads.
__attribute__((target("avx512f"))) std::size_t ProjectPinholeAvx512(
    const ProjectionParams& q, const PointCloud& cloud, std::size_t begin, std::size_t end,
    std::size_t offset, ProjectedPoints* out) {
  const std::size_t n = begin + (end - begin) / 16 * 16;
  const float* xyz = cloud.points.empty() ? nullptr : cloud.points[0].data();
  // Coordinate c of point k is element 3k + c of a|b|c (48 floats). The first permute takes the
  // elements below 32 from a|b, the second the rest from c (indices >= 16 pick the second source).
  __m512i first[3], second[3];
  for (int coord = 0; coord < 3; ++coord) {
    alignas(64) int32_t f[16], s2[16];
    for (int k = 0; k < 16; ++k) {
      const int e = 3 * k + coord;
      f[k] = e < 32 ? e : 0;
      s2[k] = e < 32 ? k : 16 + (e - 32);
    }
    first[coord] = _mm512_load_si512(f);
    second[coord] = _mm512_load_si512(s2);
  }
  __m512 R[9], t[3];
  for (int k = 0; k < 9; ++k) R[k] = _mm512_set1_ps(q.R[k]);
  for (int k = 0; k < 3; ++k) t[k] = _mm512_set1_ps(q.t[k]);
  const __m512 fx = _mm512_set1_ps(q.fx), fy = _mm512_set1_ps(q.fy);
  const __m512 cx = _mm512_set1_ps(q.cx), cy = _mm512_set1_ps(q.cy);
  const __m512 min_z = _mm512_set1_ps(q.min_z), max_z = _mm512_set1_ps(q.max_z);
  const __m512 max_u = _mm512_set1_ps(q.max_u), max_v = _mm512_set1_ps(q.max_v);
  const __m512 lo = _mm512_set1_ps(-0.5f), one = _mm512_set1_ps(1.0f), half = _mm512_set1_ps(0.5f);
  const __m512 splat_num = _mm512_set1_ps(q.splat_num), max_r = _mm512_set1_ps(q.max_r);
  const __m512i lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  for (std::size_t j = begin; j < n; j += 16) {
    const __m512 a = _mm512_loadu_ps(xyz + 3 * j);
    const __m512 b = _mm512_loadu_ps(xyz + 3 * j + 16);
    const __m512 c = _mm512_loadu_ps(xyz + 3 * j + 32);
    __m512 m[3];
    for (int coord = 0; coord < 3; ++coord) {
      m[coord] =
          _mm512_permutex2var_ps(_mm512_permutex2var_ps(a, first[coord], b), second[coord], c);
    }
    __m512 p[3];
    for (int i = 0; i < 3; ++i) {
      p[i] = _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(R[3 * i], m[0]),
                                         _mm512_add_ps(_mm512_mul_ps(R[3 * i + 1], m[1]),
                                                       _mm512_mul_ps(R[3 * i + 2], m[2]))),
                           t[i]);
    }
    const __mmask16 in_depth =
        _mm512_cmp_ps_mask(p[2], min_z, _CMP_GT_OQ) & _mm512_cmp_ps_mask(p[2], max_z, _CMP_LT_OQ);
    if (in_depth == 0) continue;
    const __m512 inv_z = _mm512_div_ps(one, p[2]);
    const __m512 u = _mm512_add_ps(_mm512_mul_ps(_mm512_mul_ps(fx, p[0]), inv_z), cx);
    const __m512 v = _mm512_add_ps(_mm512_mul_ps(_mm512_mul_ps(fy, p[1]), inv_z), cy);
    const __mmask16 mask =
        in_depth & _mm512_cmp_ps_mask(u, lo, _CMP_GE_OQ) & _mm512_cmp_ps_mask(v, lo, _CMP_GE_OQ) &
        _mm512_cmp_ps_mask(u, max_u, _CMP_LT_OQ) & _mm512_cmp_ps_mask(v, max_v, _CMP_LT_OQ);
    if (mask == 0) continue;
    // Compress the in-view lanes to the front and store all 16.
    const std::size_t at = out->size();
    StorePackedAvx512(out->u.data() + at, mask, _mm512_cvttps_epi32(_mm512_add_ps(u, half)));
    StorePackedAvx512(out->v.data() + at, mask, _mm512_cvttps_epi32(_mm512_add_ps(v, half)));
    StorePackedAvx512(out->r.data() + at, mask,
                      _mm512_cvttps_epi32(_mm512_min_ps(
                          _mm512_add_ps(_mm512_div_ps(splat_num, p[2]), half), max_r)));
    StorePackedAvx512(out->z.data() + at, mask, _mm512_castps_si512(p[2]));
    StorePackedAvx512(out->intensity.data() + at, mask,
                      _mm512_castps_si512(_mm512_loadu_ps(cloud.intensity.data() + j)));
    StorePackedAvx512(out->index.data() + at, mask,
                      _mm512_add_epi32(_mm512_set1_epi32(static_cast<int32_t>(offset + j)), lane));
    out->Commit(static_cast<std::size_t>(__builtin_popcount(mask)));
  }
  return n;
}
#pragma GCC diagnostic pop
#endif  // CAMRELOC_X86_KERNELS

// Appends the in-view points among points [begin, end) of `cloud`, in order, to `out`, with
// `kernel` (resolved: not kAuto).
void ProjectCloud(RenderKernel kernel, const ProjectionParams& q, const Camera& camera,
                  const PointCloud& cloud, std::size_t begin, std::size_t end, std::size_t offset,
                  ProjectedPoints* out) {
  std::size_t done = begin;
#if CAMRELOC_X86_KERNELS
  if (camera.model == CameraModel::kPinhole) {
    switch (kernel) {
      case RenderKernel::kAvx512:
        done = ProjectPinholeAvx512(q, cloud, begin, end, offset, out);
        break;
      case RenderKernel::kAvx2:
        done = ProjectPinholeAvx2(q, cloud, begin, end, offset, out);
        break;
      default:
        break;
    }
  }
#endif
  ProjectScalar(q, camera, cloud, done, end, offset, out);
}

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
  inline void Write(const ProjectedPoint& p) {
    const int pixel = p.v * width + p.u;
    if (Bits(depth[pixel]) - 1u >= Bits(p.z)) {
      depth[pixel] = p.z;
      intensity[pixel] = p.intensity;
      index[pixel] = p.index;
    }
  }
  // The clipped square [u0, u1] x [v0, v1] of a splat (r > 0), or false to skip it: its centre
  // already shows a point of the same surface (depth within kSameSurface) or a nearer one, so that
  // surface was splatted already or hides this point. This keeps dense clouds from re-painting the
  // same pixels many times; every pixel still shows the nearest of the splats drawn over it.
  static constexpr float kSameSurface = 1.02f;
  // Whether depth d (as bits; 0 = empty) shows the surface of a point at z or a nearer one:
  // d != 0 && d <= z * kSameSurface, which for positive floats is bits(d) - 1 < bits(bound).
  static inline bool SameSurface(uint32_t depth_bits, float z) {
    return depth_bits - 1u < Bits(z * kSameSurface);
  }
  inline bool SplatBox(const ProjectedPoint& p, int* u0, int* u1, int* v0, int* v1) const {
    if (SameSurface(Bits(depth[p.v * width + p.u]), p.z)) return false;
    *v0 = std::max(p.v - p.r, 0);
    *v1 = std::min(p.v + p.r, height - 1);
    *u0 = std::max(p.u - p.r, 0);
    *u1 = std::min(p.u + p.r, width - 1);
    return true;
  }
};

// The drawing functions take the point arrays and the target by value: locals, which the
// compiler need not reload after every (may-alias) SIMD store into the images.
void DrawScalar(ProjectedPoints::Arrays points, Target target) {
  Target* t = &target;
  for (std::size_t k = 0; k < points.size; ++k) {
    const ProjectedPoint p = points[k];
    int u0, u1, v0, v1;
    if (p.r == 0) {
      t->Write(p);
    } else if (t->SplatBox(p, &u0, &u1, &v0, &v1)) {
      const uint32_t z_bits = Target::Bits(p.z);
      for (int y = v0; y <= v1; ++y) {
        float* __restrict drow = t->depth + y * t->width;
        float* __restrict irow = t->intensity + y * t->width;
        int32_t* __restrict xrow = t->index + y * t->width;
        for (int x = u0; x <= u1; ++x) {
          const bool nearer = Target::Bits(drow[x]) - 1u >= z_bits;
          drow[x] = nearer ? p.z : drow[x];
          irow[x] = nearer ? p.intensity : irow[x];
          xrow[x] = nearer ? p.index : xrow[x];
        }
      }
    }
  }
}

// The run of splats that starts at point `it` (r > 0): the next points with the same v and r,
// at most max_run, while their squares (before clipping to the image) span at most `window`
// columns. Returns its end; [*x0, *x1] is its span clipped to the image.
inline std::size_t RunEnd(const ProjectedPoints::Arrays& points, std::size_t it, int window,
                          std::size_t max_run, int width, int* x0, int* x1) {
  const int r = points.r[it], v = points.v[it];
  int lo = points.u[it] - r, hi = points.u[it] + r;
  std::size_t end = it + 1;
  while (end < points.size && end - it < max_run && points.r[end] == r && points.v[end] == v) {
    const int new_lo = std::min(lo, points.u[end] - r), new_hi = std::max(hi, points.u[end] + r);
    if (new_hi - new_lo >= window) break;
    lo = new_lo;
    hi = new_hi;
    ++end;
  }
  *x0 = std::max(lo, 0);
  *x1 = std::min(hi, width - 1);
  return end;
}

#if CAMRELOC_X86_KERNELS
#pragma GCC diagnostic push  // as above
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
// One splat, 8 pixels of a row per step. Lanes past the splat's right edge are loaded and stored
// back unchanged (so they must lie inside the buffer: the last 7 pixels of the image take the
// scalar path). Unsigned `a >= b` is the signed `!(b > a)` after flipping the sign bits.
__attribute__((target("avx2"))) inline void DrawOneAvx2(const ProjectedPoint& p, int u0, int u1,
                                                        int v0, int v1, Target* t) {
  const std::size_t pixels = static_cast<std::size_t>(t->width) * t->height;
  const __m256i sign = _mm256_set1_epi32(INT32_MIN);
  const __m256i one = _mm256_set1_epi32(1);
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256i z_flipped =
      _mm256_xor_si256(_mm256_set1_epi32(static_cast<int32_t>(Target::Bits(p.z))), sign);
  const __m256 vz = _mm256_set1_ps(p.z), vi = _mm256_set1_ps(p.intensity);
  const __m256i vidx = _mm256_set1_epi32(p.index);
  for (int y = v0; y <= v1; ++y) {
    const std::size_t row = static_cast<std::size_t>(y) * t->width;
    for (int x = u0; x <= u1; x += 8) {
      if (row + x + 8 > pixels) {  // scalar tail at the very end of the buffer
        for (int k = x; k <= u1; ++k) {
          const std::size_t i = row + k;
          if (Target::Bits(t->depth[i]) - 1u >= Target::Bits(p.z)) {
            t->depth[i] = p.z;
            t->intensity[i] = p.intensity;
            t->index[i] = p.index;
          }
        }
        break;
      }
      float* d = t->depth + row + x;
      float* in = t->intensity + row + x;
      int32_t* ix = t->index + row + x;
      const __m256i old = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(d));
      const __m256i old_flipped = _mm256_xor_si256(_mm256_sub_epi32(old, one), sign);
      const __m256i inside = _mm256_cmpgt_epi32(_mm256_set1_epi32(u1 - x + 1), lane);
      const __m256i nearer =
          _mm256_andnot_si256(_mm256_cmpgt_epi32(z_flipped, old_flipped), inside);
      const __m256 m = _mm256_castsi256_ps(nearer);
      _mm256_storeu_ps(d, _mm256_blendv_ps(_mm256_castsi256_ps(old), vz, m));
      _mm256_storeu_ps(in, _mm256_blendv_ps(_mm256_loadu_ps(in), vi, m));
      _mm256_storeu_si256(
          reinterpret_cast<__m256i*>(ix),
          _mm256_castps_si256(_mm256_blendv_ps(
              _mm256_castsi256_ps(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(ix))),
              _mm256_castsi256_ps(vidx), m)));
    }
  }
}

// Blends `value` into 8 pixels at p where `mask` is set (the others are stored back unchanged).
__attribute__((target("avx2"), always_inline)) inline void BlendStore(int32_t* p, __m256i value,
                                                                      __m256i mask) {
  const __m256i old = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p));
  _mm256_storeu_si256(
      reinterpret_cast<__m256i*>(p),
      _mm256_castps_si256(_mm256_blendv_ps(_mm256_castsi256_ps(old), _mm256_castsi256_ps(value),
                                           _mm256_castsi256_ps(mask))));
}

// Entry `id` (0..15) of the 16-entry table a|b, per lane.
__attribute__((target("avx2"), always_inline)) inline __m256i Lookup16(__m256i a, __m256i b,
                                                                       __m256i id) {
  return _mm256_castps_si256(
      _mm256_blendv_ps(_mm256_castsi256_ps(_mm256_permutevar8x32_epi32(a, id)),
                       _mm256_castsi256_ps(_mm256_permutevar8x32_epi32(b, id)),
                       _mm256_castsi256_ps(_mm256_cmpgt_epi32(id, _mm256_set1_epi32(7)))));
}

// A run of splats: points [it, run_end), the first being p, spanning columns x0..x1 (see
// DrawInRuns). Drawn as in DrawRunAvx512 (see there; the same composite-row argument makes the
// images identical), with a window of 16 columns as two vectors of 8 and vector masks.
constexpr int kAvx2Window = 16;
__attribute__((target("avx2"), always_inline)) inline void DrawRunAvx2(
    const ProjectedPoints::Arrays& points, const ProjectedPoint& p, std::size_t it,
    std::size_t run_end, int x0, int x1, Target* t) {
  const int w = t->width, h = t->height;
  const std::size_t pixels = static_cast<std::size_t>(w) * h;
  const __m256i sign = _mm256_set1_epi32(INT32_MIN), one = _mm256_set1_epi32(1);
  const __m256i lane = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
  const __m256i col_lo = _mm256_add_epi32(lane, _mm256_set1_epi32(x0));
  const __m256i col_hi = _mm256_add_epi32(col_lo, _mm256_set1_epi32(8));
  const __m256i last = _mm256_set1_epi32(x1 + 1);
  const __m256i in_lo = _mm256_cmpgt_epi32(last, col_lo), in_hi = _mm256_cmpgt_epi32(last, col_hi);
  const __m256i reach = _mm256_set1_epi32(p.r + 1);
  __m256i d_lo = _mm256_setzero_si256(), d_hi = d_lo, win_lo = d_lo, win_hi = d_lo;
  __m256i cov_lo = d_lo, cov_hi = d_lo;
  const uint32_t* centre_row =
      reinterpret_cast<const uint32_t*>(t->depth) + static_cast<std::size_t>(p.v) * w;
  for (std::size_t k = it; k < run_end; ++k) {
    const int u = points.u[k];
    const float z = points.z[k];
    const int c = u - x0;
    const uint32_t composite = static_cast<uint32_t>(_mm256_cvtsi256_si32(
        _mm256_permutevar8x32_epi32(c < 8 ? d_lo : d_hi, _mm256_set1_epi32(c & 7))));
    if (Target::SameSurface(centre_row[u], z) || Target::SameSurface(composite, z)) continue;
    const __m256i vu = _mm256_set1_epi32(u);
    const __m256i c_lo = _mm256_and_si256(
        in_lo, _mm256_cmpgt_epi32(reach, _mm256_abs_epi32(_mm256_sub_epi32(col_lo, vu))));
    const __m256i c_hi = _mm256_and_si256(
        in_hi, _mm256_cmpgt_epi32(reach, _mm256_abs_epi32(_mm256_sub_epi32(col_hi, vu))));
    cov_lo = _mm256_or_si256(cov_lo, c_lo);
    cov_hi = _mm256_or_si256(cov_hi, c_hi);
    const __m256i zb = _mm256_set1_epi32(static_cast<int32_t>(Target::Bits(z)));
    const __m256i zf = _mm256_xor_si256(zb, sign);
    const __m256i id = _mm256_set1_epi32(static_cast<int32_t>(k - it));
    const __m256i n_lo = _mm256_andnot_si256(
        _mm256_cmpgt_epi32(zf, _mm256_xor_si256(_mm256_sub_epi32(d_lo, one), sign)), c_lo);
    const __m256i n_hi = _mm256_andnot_si256(
        _mm256_cmpgt_epi32(zf, _mm256_xor_si256(_mm256_sub_epi32(d_hi, one), sign)), c_hi);
    d_lo = _mm256_blendv_epi8(d_lo, zb, n_lo);
    d_hi = _mm256_blendv_epi8(d_hi, zb, n_hi);
    win_lo = _mm256_blendv_epi8(win_lo, id, n_lo);
    win_hi = _mm256_blendv_epi8(win_hi, id, n_hi);
  }
  if (_mm256_testz_si256(_mm256_or_si256(cov_lo, cov_hi), _mm256_or_si256(cov_lo, cov_hi))) {
    return;
  }
  // Intensity and index of each column's member (16-entry tables; 32 entries of slack).
  const auto* intensity = reinterpret_cast<const __m256i*>(points.intensity + it);
  const auto* index = reinterpret_cast<const __m256i*>(points.index + it);
  const __m256i ta = _mm256_loadu_si256(intensity), tb = _mm256_loadu_si256(intensity + 1);
  const __m256i xa = _mm256_loadu_si256(index), xb = _mm256_loadu_si256(index + 1);
  const __m256i i_lo = Lookup16(ta, tb, win_lo), i_hi = Lookup16(ta, tb, win_hi);
  const __m256i x_lo = Lookup16(xa, xb, win_lo), x_hi = Lookup16(xa, xb, win_hi);
  const __m256i dz_lo = _mm256_xor_si256(d_lo, sign), dz_hi = _mm256_xor_si256(d_hi, sign);
  const int v0 = std::max(p.v - p.r, 0), v1 = std::min(p.v + p.r, h - 1);
  const bool hi = !_mm256_testz_si256(cov_hi, cov_hi);
  if (static_cast<std::size_t>(v1) * w + x0 + 16 > pixels) {  // the image's last pixels
    alignas(32) int32_t cd[16], ci[16], cx[16], cc[16];
    _mm256_store_si256(reinterpret_cast<__m256i*>(cd), d_lo);
    _mm256_store_si256(reinterpret_cast<__m256i*>(cd + 8), d_hi);
    _mm256_store_si256(reinterpret_cast<__m256i*>(ci), i_lo);
    _mm256_store_si256(reinterpret_cast<__m256i*>(ci + 8), i_hi);
    _mm256_store_si256(reinterpret_cast<__m256i*>(cx), x_lo);
    _mm256_store_si256(reinterpret_cast<__m256i*>(cx + 8), x_hi);
    _mm256_store_si256(reinterpret_cast<__m256i*>(cc), cov_lo);
    _mm256_store_si256(reinterpret_cast<__m256i*>(cc + 8), cov_hi);
    for (int y = v0; y <= v1; ++y) {
      for (int k = 0; k < 16 && x0 + k <= x1; ++k) {
        const std::size_t i = static_cast<std::size_t>(y) * w + x0 + k;
        if (cc[k] == 0 || Target::Bits(t->depth[i]) - 1u < static_cast<uint32_t>(cd[k])) {
          continue;
        }
        std::memcpy(&t->depth[i], &cd[k], sizeof(float));
        std::memcpy(&t->intensity[i], &ci[k], sizeof(float));
        t->index[i] = cx[k];
      }
    }
    return;
  }
  for (int y = v0; y <= v1; ++y) {
    const std::size_t row = static_cast<std::size_t>(y) * w + x0;
    int32_t* d = reinterpret_cast<int32_t*>(t->depth + row);
    int32_t* in = reinterpret_cast<int32_t*>(t->intensity + row);
    int32_t* ix = t->index + row;
    const __m256i old_lo = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(d));
    const __m256i n_lo = _mm256_andnot_si256(
        _mm256_cmpgt_epi32(dz_lo, _mm256_xor_si256(_mm256_sub_epi32(old_lo, one), sign)), cov_lo);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(d), _mm256_blendv_epi8(old_lo, d_lo, n_lo));
    BlendStore(in, i_lo, n_lo);
    BlendStore(ix, x_lo, n_lo);
    if (!hi) continue;
    const __m256i old_hi = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(d + 8));
    const __m256i n_hi = _mm256_andnot_si256(
        _mm256_cmpgt_epi32(dz_hi, _mm256_xor_si256(_mm256_sub_epi32(old_hi, one), sign)), cov_hi);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(d + 8), _mm256_blendv_epi8(old_hi, d_hi, n_hi));
    BlendStore(in + 8, i_hi, n_hi);
    BlendStore(ix + 8, x_hi, n_hi);
  }
}

// One splat, 16 pixels of a row per step, with masked loads and stores (nothing outside the splat
// is touched).
__attribute__((target("avx512f"))) inline void DrawOneAvx512(const ProjectedPoint& p, int u0,
                                                             int u1, int v0, int v1, Target* t) {
  const __m512i one = _mm512_set1_epi32(1);
  const __m512i z_bits = _mm512_set1_epi32(static_cast<int32_t>(Target::Bits(p.z)));
  const __m512 vz = _mm512_set1_ps(p.z), vi = _mm512_set1_ps(p.intensity);
  const __m512i vidx = _mm512_set1_epi32(p.index);
  for (int y = v0; y <= v1; ++y) {
    float* drow = t->depth + static_cast<std::size_t>(y) * t->width;
    float* irow = t->intensity + static_cast<std::size_t>(y) * t->width;
    int32_t* xrow = t->index + static_cast<std::size_t>(y) * t->width;
    for (int x = u0; x <= u1; x += 16) {
      const int n = std::min(16, u1 - x + 1);
      const __mmask16 in_splat = static_cast<__mmask16>((1u << n) - 1u);
      const __m512i old = _mm512_maskz_loadu_epi32(in_splat, drow + x);
      const __mmask16 nearer =
          _mm512_mask_cmp_epu32_mask(in_splat, _mm512_sub_epi32(old, one), z_bits, _MM_CMPINT_NLT);
      _mm512_mask_storeu_ps(drow + x, nearer, vz);
      _mm512_mask_storeu_ps(irow + x, nearer, vi);
      _mm512_mask_storeu_epi32(xrow + x, nearer, vidx);
    }
  }
}

// Bits lo..hi (inclusive, hi - lo < 32) set.
inline uint32_t BitRange(int lo, int hi) {
  const int n = hi - lo + 1;
  return (n >= 32 ? ~0u : (1u << n) - 1u) << lo;
}

// A run's composite row (32 columns as two halves) and the columns it covers.
struct CompositeRow {
  __m512i d_lo, d_hi, i_lo, i_hi, x_lo, x_hi;
  __mmask16 cov_lo, cov_hi;
};

// 16 pixels of a row: masked (nothing outside `m` is read) or full width (faster).
template <bool kMasked>
__attribute__((target("avx512f"), always_inline)) inline __m512i LoadRow(__mmask16 m,
                                                                         const int32_t* p) {
  return kMasked ? _mm512_maskz_loadu_epi32(m, p) : _mm512_loadu_si512(p);
}

// One z-test per pixel of rows v0..v1 against the composite row starting at column x0.
template <bool kMaskedLoads>
__attribute__((target("avx512f"), always_inline)) inline void DrawRows(const CompositeRow& c,
                                                                       int x0, int v0, int v1,
                                                                       Target* t) {
  const __m512i one = _mm512_set1_epi32(1);
  for (int y = v0; y <= v1; ++y) {
    const std::size_t row = static_cast<std::size_t>(y) * t->width + x0;
    int32_t* d = reinterpret_cast<int32_t*>(t->depth + row);
    int32_t* in = reinterpret_cast<int32_t*>(t->intensity + row);
    int32_t* ix = t->index + row;
    const __mmask16 n_lo = _mm512_mask_cmp_epu32_mask(
        c.cov_lo, _mm512_sub_epi32(LoadRow<kMaskedLoads>(c.cov_lo, d), one), c.d_lo,
        _MM_CMPINT_NLT);
    _mm512_mask_storeu_epi32(d, n_lo, c.d_lo);
    _mm512_mask_storeu_epi32(in, n_lo, c.i_lo);
    _mm512_mask_storeu_epi32(ix, n_lo, c.x_lo);
    if (c.cov_hi == 0) continue;
    const __mmask16 n_hi = _mm512_mask_cmp_epu32_mask(
        c.cov_hi, _mm512_sub_epi32(LoadRow<kMaskedLoads>(c.cov_hi, d + 16), one), c.d_hi,
        _MM_CMPINT_NLT);
    _mm512_mask_storeu_epi32(d + 16, n_hi, c.d_hi);
    _mm512_mask_storeu_epi32(in + 16, n_hi, c.i_hi);
    _mm512_mask_storeu_epi32(ix + 16, n_hi, c.x_hi);
  }
}

// Consecutive splats of a scan ring usually share their rows (same v and r) and overlap. A run of
// up to 32 such splats whose union spans at most 32 columns (see DrawInRuns) is drawn at once,
// exactly as drawing its splats one by one would:
// - SplatBox's centre test is decided first, splat by splat, on the centre row as the earlier
//   splats of the run leave it (in registers).
// - Every row of the run sees the same splats over the same columns. Applied in order to a pixel
//   of depth D, they leave min(D, C) (ties to the splat), where C is what they leave on an empty
//   pixel: one z-test against that composite row C per pixel gives the same images.
constexpr int kAvx512Window = 32;
__attribute__((target("avx512f"), always_inline)) inline void DrawRunAvx512(
    const ProjectedPoints::Arrays& points, const ProjectedPoint& p, std::size_t it,
    std::size_t run_end, int x0, int x1, Target* t) {
  const __m512i one = _mm512_set1_epi32(1);
  const int w = t->width, h = t->height;
  const uint32_t window = BitRange(0, x1 - x0);
  const uint64_t square = (uint64_t{1} << (2 * p.r + 1)) - 1u;
  // Composite row: per column, the depth and the member (run position) that the run's drawn
  // splats leave on an empty pixel; low and high 16 columns.
  __m512i d_lo = _mm512_setzero_si512(), d_hi = d_lo, win_lo = d_lo, win_hi = d_lo;
  uint32_t covered = 0;
  const uint32_t* centre_row =
      reinterpret_cast<const uint32_t*>(t->depth) + static_cast<std::size_t>(p.v) * w;
  for (std::size_t k = it; k < run_end; ++k) {
    const int u = points.u[k];
    const float z = points.z[k];
    // SplatBox's test on the centre row as the earlier splats of the run leave it: min(initial
    // depth, composite depth), i.e. either one.
    const int c = u - x0;
    const uint32_t composite = static_cast<uint32_t>(_mm512_cvtsi512_si32(
        _mm512_permutexvar_epi32(_mm512_set1_epi32(c & 15), c < 16 ? d_lo : d_hi)));
    if (Target::SameSurface(centre_row[u], z) || Target::SameSurface(composite, z)) continue;
    const uint32_t m = static_cast<uint32_t>((square << (u - p.r - x0 + 32)) >> 32) & window;
    covered |= m;
    const __m512i zb = _mm512_set1_epi32(static_cast<int32_t>(Target::Bits(z)));
    const __m512i id = _mm512_set1_epi32(static_cast<int32_t>(k - it));
    const __mmask16 n_lo = _mm512_mask_cmp_epu32_mask(
        static_cast<__mmask16>(m), _mm512_sub_epi32(d_lo, one), zb, _MM_CMPINT_NLT);
    const __mmask16 n_hi = _mm512_mask_cmp_epu32_mask(
        static_cast<__mmask16>(m >> 16), _mm512_sub_epi32(d_hi, one), zb, _MM_CMPINT_NLT);
    d_lo = _mm512_mask_mov_epi32(d_lo, n_lo, zb);
    d_hi = _mm512_mask_mov_epi32(d_hi, n_hi, zb);
    win_lo = _mm512_mask_mov_epi32(win_lo, n_lo, id);
    win_hi = _mm512_mask_mov_epi32(win_hi, n_hi, id);
  }
  if (covered == 0) return;
  // Intensity and index of each column's member, looked up in the run's own arrays.
  // (The lists have 32 entries of slack, so 32 can be loaded from any point; the entries past
  // the run are never looked up.)
  const __m512i t0 = _mm512_loadu_si512(points.intensity + it);
  const __m512i t1 = _mm512_loadu_si512(points.intensity + it + 16);
  const __m512i u0 = _mm512_loadu_si512(points.index + it);
  const __m512i u1 = _mm512_loadu_si512(points.index + it + 16);
  const __m512i i_lo = _mm512_permutex2var_epi32(t0, win_lo, t1);
  const __m512i i_hi = _mm512_permutex2var_epi32(t0, win_hi, t1);
  const __m512i x_lo = _mm512_permutex2var_epi32(u0, win_lo, u1);
  const __m512i x_hi = _mm512_permutex2var_epi32(u0, win_hi, u1);
  const int v0 = std::max(p.v - p.r, 0), v1 = std::min(p.v + p.r, h - 1);
  const __mmask16 cov_lo = static_cast<__mmask16>(covered);
  const __mmask16 cov_hi = static_cast<__mmask16>(covered >> 16);
  const CompositeRow composite{d_lo, d_hi, i_lo, i_hi, x_lo, x_hi, cov_lo, cov_hi};
  // Full-width loads (masked loads are slower) read up to 31 pixels past x0: fine but at the
  // very end of the image.
  if (static_cast<std::size_t>(v1) * w + x0 + 32 <= static_cast<std::size_t>(w) * h) {
    DrawRows</*kMaskedLoads=*/false>(composite, x0, v0, v1, t);
  } else {
    DrawRows</*kMaskedLoads=*/true>(composite, x0, v0, v1, t);
  }
}

// The drawing loop of the SIMD kernels: single pixels (r == 0) are written directly, splats wider
// than the kernel's run window one by one (draw_one), and the others in runs (draw_run; see
// RunEnd). Inlined into each kernel's DrawAvx* below, compiled for its instruction set.
template <int kWindow, typename DrawOne, typename DrawRun>
__attribute__((always_inline)) inline void DrawInRuns(ProjectedPoints::Arrays points, Target target,
                                                      DrawOne draw_one, DrawRun draw_run) {
  Target* t = &target;
  std::size_t it = 0;
  while (it < points.size) {
    const ProjectedPoint p = points[it];
    int u0, u1, v0, v1;
    if (p.r == 0) {
      t->Write(p);
      ++it;
    } else if (2 * p.r + 1 > kWindow) {
      if (t->SplatBox(p, &u0, &u1, &v0, &v1)) draw_one(p, u0, u1, v0, v1, t);
      ++it;
    } else {
      const std::size_t end = RunEnd(points, it, kWindow, kWindow, t->width, &u0, &u1);
      draw_run(points, p, it, end, u0, u1, t);
      it = end;
    }
  }
}
__attribute__((target("avx512f"))) void DrawAvx512(ProjectedPoints::Arrays points, Target target) {
  DrawInRuns<kAvx512Window>(points, target, DrawOneAvx512, DrawRunAvx512);
}
__attribute__((target("avx2"))) void DrawAvx2(ProjectedPoints::Arrays points, Target target) {
  DrawInRuns<kAvx2Window>(points, target, DrawOneAvx2, DrawRunAvx2);
}
#pragma GCC diagnostic pop
#endif  // CAMRELOC_X86_KERNELS

// Draws `points` with `kernel` (resolved: not kAuto).
void Draw(RenderKernel kernel, const ProjectedPoints::Arrays& points, const Target& target) {
  switch (kernel) {
#if CAMRELOC_X86_KERNELS
    case RenderKernel::kAvx512:
      DrawAvx512(points, target);
      return;
    case RenderKernel::kAvx2:
      DrawAvx2(points, target);
      return;
#endif
    default:
      DrawScalar(points, target);
  }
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
  if (!RenderKernelSupported(kernel)) {
    throw std::invalid_argument(std::string("RenderOptions.kernel: ") + RenderKernelName(kernel) +
                                " is not supported by this CPU or build");
  }
}

bool RenderKernelSupported(RenderKernel kernel) {
  switch (kernel) {
    case RenderKernel::kAuto:
    case RenderKernel::kScalar:
      return true;
#if CAMRELOC_X86_KERNELS
    case RenderKernel::kAvx2:
      return __builtin_cpu_supports("avx2");
    case RenderKernel::kAvx512:
      return __builtin_cpu_supports("avx512f");
#endif
    default:
      return false;
  }
}

RenderKernel ResolveRenderKernel(RenderKernel kernel) {
  if (kernel != RenderKernel::kAuto) return kernel;
  if (RenderKernelSupported(RenderKernel::kAvx512)) return RenderKernel::kAvx512;
  if (RenderKernelSupported(RenderKernel::kAvx2)) return RenderKernel::kAvx2;
  return RenderKernel::kScalar;
}

const char* RenderKernelName(RenderKernel kernel) {
  switch (kernel) {
    case RenderKernel::kAuto:
      return "auto";
    case RenderKernel::kScalar:
      return "scalar";
    case RenderKernel::kAvx2:
      return "avx2";
    case RenderKernel::kAvx512:
      return "avx512";
  }
  return "unknown";
}

void Render(const RenderOptions& options, const Camera& camera,
            const Eigen::Isometry3d& cam_from_map,
            const std::vector<std::shared_ptr<const PointCloud>>& clouds, RenderedView* view) {
  options.Check();
  camera.Check();
  if (!cam_from_map.matrix().allFinite()) {
    throw std::invalid_argument("Render: cam_from_map has non-finite entries");
  }
  std::size_t total = 0;
  for (const auto& cloud : clouds) {
    if (!cloud) throw std::invalid_argument("Render: null cloud");
    total += cloud->size();
  }
  if (total > static_cast<std::size_t>(INT32_MAX)) {
    throw std::invalid_argument("Render: more than 2^31 points in one view");
  }
  view->camera = camera;
  view->cam_from_map = cam_from_map;
  view->clouds = clouds;
  view->cloud_offsets.clear();
  for (std::size_t k = 0, offset = 0; k < clouds.size(); offset += clouds[k++]->size()) {
    view->cloud_offsets.push_back(offset);
  }
  view->depth.create(camera.height, camera.width, CV_32F);
  view->intensity.create(camera.height, camera.width, CV_32F);
  view->index.create(camera.height, camera.width, CV_32S);
  // Plain memsets (create() allocates continuous images): 0.0f is all zero bits, -1 all one bits.
  const std::size_t pixels = static_cast<std::size_t>(camera.width) * camera.height;
  std::memset(view->depth.data, 0, pixels * sizeof(float));
  std::memset(view->intensity.data, 0, pixels * sizeof(float));
  std::memset(view->index.data, 0xFF, pixels * sizeof(int32_t));
  const ProjectionParams params = MakeParams(options, camera, cam_from_map.cast<float>());
  // Project, then draw, a chunk of points at a time: the drawing loop is then free of projection
  // branches and runs on the widest kernel, and the scratch list (kept per thread) stays small.
  // Drawing chunk by chunk in order gives the same images as drawing all at once.
  constexpr std::size_t kChunk = std::size_t{1} << 15;
  thread_local ProjectedPoints projected;
  const RenderKernel kernel = ResolveRenderKernel(options.kernel);
  Target target{view->depth.ptr<float>(), view->intensity.ptr<float>(), view->index.ptr<int32_t>(),
                camera.width, camera.height};
  view->num_points_in_view = 0;
  for (std::size_t k = 0; k < clouds.size(); ++k) {
    const PointCloud& cloud = *clouds[k];
    for (std::size_t begin = 0; begin < cloud.size(); begin += kChunk) {
      projected.Reset(kChunk);
      ProjectCloud(kernel, params, camera, cloud, begin, std::min(cloud.size(), begin + kChunk),
                   view->cloud_offsets[k], &projected);
      view->num_points_in_view += projected.size();
      Draw(kernel, projected.arrays(), target);
    }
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
