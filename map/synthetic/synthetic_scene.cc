#include "map/synthetic/synthetic_scene.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace camreloc {

namespace {

using Eigen::Vector2d;
using Eigen::Vector3d;
using Eigen::Vector3f;

constexpr double kInf = std::numeric_limits<double>::infinity();

// Indexed by MaterialId. Albedo (visible) and NIR reflectivity are chosen independently, as real
// surfaces are: grass dark/bright-NIR, IR-absorbing white paint, retroreflective signs and paint.
const MaterialInfo kMaterials[kNumMaterials] = {
    //  name              albedo (linear RGB)          nir   retro spec  drop  jitter
    {"none", {0.0f, 0.0f, 0.0f}, 0.00f, 0.0f, 0.0f, 1.0f, 0.0f},
    {"asphalt", {0.11f, 0.11f, 0.115f}, 0.30f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"asphalt_patch", {0.055f, 0.055f, 0.06f}, 0.42f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"wet_asphalt", {0.05f, 0.05f, 0.055f}, 0.04f, 0.0f, 0.35f, 0.4f, 0.0f},
    {"lane_paint", {0.80f, 0.80f, 0.78f}, 0.65f, 0.6f, 0.0f, 0.0f, 0.0f},
    {"kerb", {0.55f, 0.54f, 0.52f}, 0.45f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"sidewalk", {0.40f, 0.38f, 0.36f}, 0.35f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"grass", {0.07f, 0.16f, 0.04f}, 0.62f, 0.0f, 0.0f, 0.02f, 0.02f},
    {"brick_facade", {0.42f, 0.17f, 0.10f}, 0.55f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"plaster_facade", {0.78f, 0.76f, 0.70f}, 0.12f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"concrete_facade", {0.42f, 0.42f, 0.40f}, 0.38f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"dark_cladding", {0.05f, 0.05f, 0.06f}, 0.58f, 0.0f, 0.05f, 0.0f, 0.0f},
    {"window_glass", {0.03f, 0.035f, 0.04f}, 0.03f, 0.0f, 0.45f, 0.55f, 0.0f},
    {"window_frame", {0.75f, 0.75f, 0.73f}, 0.50f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"door", {0.22f, 0.12f, 0.06f}, 0.48f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"roof", {0.16f, 0.15f, 0.15f}, 0.25f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"pole_metal", {0.45f, 0.46f, 0.47f}, 0.32f, 0.0f, 0.1f, 0.0f, 0.0f},
    {"sign_face", {1.0f, 1.0f, 1.0f}, 0.92f, 1.0f, 0.0f, 0.0f, 0.0f},
    {"sign_back", {0.35f, 0.35f, 0.36f}, 0.28f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"car_paint", {1.0f, 1.0f, 1.0f}, 1.00f, 0.0f, 0.15f, 0.0f, 0.0f},
    {"car_glass", {0.02f, 0.022f, 0.025f}, 0.03f, 0.0f, 0.4f, 0.5f, 0.0f},
    {"tire", {0.03f, 0.03f, 0.03f}, 0.06f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"license_plate", {0.85f, 0.85f, 0.80f}, 0.90f, 1.0f, 0.0f, 0.0f, 0.0f},
    {"tree_trunk", {0.16f, 0.11f, 0.07f}, 0.40f, 0.0f, 0.0f, 0.0f, 0.0f},
    {"foliage", {0.05f, 0.13f, 0.03f}, 0.55f, 0.0f, 0.0f, 0.15f, 0.08f},
};

std::uint64_t SplitMix(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

// Deterministic, portable generator for scene layout (std distributions differ across libraries).
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : state_(SplitMix(seed)) {}
  double Uniform() { return HashUniform(state_++); }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  bool Bernoulli(double p) { return Uniform() < p; }
  int Int(int n) { return std::min(n - 1, static_cast<int>(Uniform() * n)); }

 private:
  std::uint64_t state_;
};

// Value noise in [0, 1) on the integer lattice, bilinear with smoothstep (Perlin 1985 style).
float ValueNoise(double x, double y, std::uint64_t seed) {
  const double fx = std::floor(x), fy = std::floor(y);
  const auto ix = static_cast<std::int64_t>(fx), iy = static_cast<std::int64_t>(fy);
  auto lattice = [&](std::int64_t i, std::int64_t j) {
    return HashUniform(HashCombine(
        seed, HashCombine(static_cast<std::uint64_t>(i), static_cast<std::uint64_t>(j))));
  };
  double sx = x - fx, sy = y - fy;
  sx = sx * sx * (3.0 - 2.0 * sx);
  sy = sy * sy * (3.0 - 2.0 * sy);
  const double a = lattice(ix, iy) + sx * (lattice(ix + 1, iy) - lattice(ix, iy));
  const double b = lattice(ix, iy + 1) + sx * (lattice(ix + 1, iy + 1) - lattice(ix, iy + 1));
  return static_cast<float>(a + sy * (b - a));
}

// Three-octave fractal noise in [0, 1).
float Fbm(const Vector2d& uv, std::uint64_t seed) {
  return (4.0f * ValueNoise(uv.x(), uv.y(), seed) +
          2.0f * ValueNoise(2.03 * uv.x(), 2.03 * uv.y(), seed + 1) +
          1.0f * ValueNoise(4.11 * uv.x(), 4.11 * uv.y(), seed + 2)) /
         7.0f;
}

// 2D texture coordinates on a surface: the two world axes most orthogonal to the normal.
Vector2d TexCoords(const Vector3d& p, const Vector3d& n) {
  const Vector3d a = n.cwiseAbs();
  if (a.z() >= a.x() && a.z() >= a.y()) return {p.x(), p.y()};
  if (a.x() >= a.y()) return {p.y(), p.z()};
  return {p.x(), p.z()};
}

// Face index of an axis-aligned box normal: 0 -x, 1 +x, 2 -y, 3 +y, 4 -z, 5 +z.
int FaceIndex(const Vector3d& n) {
  const Vector3d a = n.cwiseAbs();
  if (a.z() >= a.x() && a.z() >= a.y()) return n.z() > 0 ? 5 : 4;
  if (a.x() >= a.y()) return n.x() > 0 ? 1 : 0;
  return n.y() > 0 ? 3 : 2;
}

// Position along a vertical box face (from its low corner) and the face length.
void FaceCoords(const Primitive& b, int face, const Vector3d& p, double* u, double* width) {
  const bool normal_x = face <= 1;
  *u = normal_x ? p.y() - b.lo.y() : p.x() - b.lo.x();
  *width = normal_x ? b.hi.y() - b.lo.y() : b.hi.x() - b.lo.x();
}

double PositiveMod(double a, double m) { return a - m * std::floor(a / m); }

// Visible albedo factor of paving tiles: dark joints, per-tile brightness.
float TileScale(const Vector2d& uv, std::uint64_t seed) {
  constexpr double kTile = 0.5;
  if (PositiveMod(uv.x(), kTile) < 0.02 || PositiveMod(uv.y(), kTile) < 0.02) return 0.55f;
  const auto ti = static_cast<std::uint64_t>(std::floor(uv.x() / kTile) + 1e6);
  const auto tj = static_cast<std::uint64_t>(std::floor(uv.y() / kTile) + 1e6);
  return 0.85f + 0.3f * static_cast<float>(HashUniform(HashCombine(seed, ti * 1000003u + tj)));
}

// Running-bond bricks (0.25 x 0.075 m) with light mortar joints.
Vector3f BrickAlbedo(const Vector2d& uv, const Vector3f& brick, std::uint64_t seed) {
  constexpr double kHeight = 0.075, kWidth = 0.25, kJoint = 0.012;
  const double row = std::floor(uv.y() / kHeight);
  const double shifted = uv.x() + (PositiveMod(row, 2.0) > 0.5 ? 0.5 * kWidth : 0.0);
  if (PositiveMod(uv.y(), kHeight) < kJoint || PositiveMod(shifted, kWidth) < kJoint) {
    return Vector3f(0.45f, 0.43f, 0.40f);
  }
  const auto key = static_cast<std::uint64_t>(row + 1e6) * 1000003u +
                   static_cast<std::uint64_t>(std::floor(shifted / kWidth) + 1e6);
  return brick * (0.75f + 0.5f * static_cast<float>(HashUniform(HashCombine(seed, key))));
}

// Printed sign face at plate coordinates q in [-1, 1]^2: coloured rim, white field, black symbol.
Vector3f SignAlbedo(const SignDetail& sign, const Vector2d& q) {
  if (q.norm() > 0.72) return sign.color;
  bool symbol = false;
  if (sign.symbol == 1) symbol = std::abs(q.y()) < 0.18 && std::abs(q.x()) < 0.55;
  if (sign.symbol == 2) {
    symbol = q.y() > -0.4 && q.y() < 0.5 && std::abs(q.x()) < 0.5 * (0.5 - q.y());
  }
  return symbol ? Vector3f::Constant(0.03f) : Vector3f(0.8f, 0.8f, 0.78f);
}

// A row of dark glyphs across the middle of a licence plate (q: metres from its centre).
bool PlateGlyph(const Vector2d& q) {
  return std::abs(q.y()) < 0.035 && std::abs(q.x()) < 0.2 && PositiveMod(q.x() * 20.0, 1.0) < 0.6;
}

// ------------------------------------------------------------------ ray / primitive tests

// Slab test (Kay & Kajiya 1986). Rays starting inside report the exit face.
bool IntersectBox(const Primitive& b, const Vector3d& o, const Vector3d& inv_d, double t_min,
                  double t_max, double* t, Vector3d* n) {
  double t0 = -kInf, t1 = kInf;
  int axis0 = 0, axis1 = 0;
  for (int k = 0; k < 3; ++k) {
    double ta = (b.lo[k] - o[k]) * inv_d[k], tb = (b.hi[k] - o[k]) * inv_d[k];
    if (std::isnan(ta) || std::isnan(tb)) {  // parallel ray exactly on a slab plane
      if (o[k] < b.lo[k] || o[k] > b.hi[k]) return false;
      continue;
    }
    if (ta > tb) std::swap(ta, tb);
    if (ta > t0) t0 = ta, axis0 = k;
    if (tb < t1) t1 = tb, axis1 = k;
  }
  if (t0 > t1) return false;
  const bool entering = t0 > t_min;
  const double th = entering ? t0 : t1;
  if (th <= t_min || th > t_max) return false;
  const int axis = entering ? axis0 : axis1;
  *t = th;
  *n = Vector3d::Zero();
  (*n)[axis] = (inv_d[axis] > 0) == entering ? -1.0 : 1.0;
  return true;
}

bool IntersectCylinder(const Primitive& c, const Vector3d& o, const Vector3d& d, double t_min,
                       double t_max, double* t, Vector3d* n) {
  const double ox = o.x() - c.lo.x(), oy = o.y() - c.lo.y();
  const double r2 = c.radius * c.radius;
  double best = t_max;
  bool found = false;
  const double a = d.x() * d.x() + d.y() * d.y();
  if (a > 1e-14) {
    const double b = ox * d.x() + oy * d.y();
    const double disc = b * b - a * (ox * ox + oy * oy - r2);
    if (disc >= 0.0) {
      const double s = std::sqrt(disc);
      for (double th : {(-b - s) / a, (-b + s) / a}) {
        const double z = o.z() + th * d.z();
        if (th > t_min && th <= best && z >= c.lo.z() && z <= c.hi.z()) {
          best = th;
          *n = Vector3d(ox + th * d.x(), oy + th * d.y(), 0.0) / c.radius;
          found = true;
          break;
        }
      }
    }
  }
  if (std::abs(d.z()) > 1e-14) {
    for (double zc : {c.lo.z(), c.hi.z()}) {
      const double th = (zc - o.z()) / d.z();
      const double px = ox + th * d.x(), py = oy + th * d.y();
      if (th > t_min && th <= best && px * px + py * py <= r2) {
        best = th;
        *n = Vector3d(0, 0, zc == c.hi.z() ? 1.0 : -1.0);
        found = true;
      }
    }
  }
  if (found) *t = best;
  return found;
}

bool IntersectSphere(const Primitive& s, const Vector3d& o, const Vector3d& d, double t_min,
                     double t_max, double* t, Vector3d* n) {
  const Vector3d oc = o - s.lo;
  const double b = oc.dot(d);
  const double disc = b * b - (oc.squaredNorm() - s.radius * s.radius);
  if (disc < 0.0) return false;
  const double q = std::sqrt(disc);
  for (double th : {-b - q, -b + q}) {
    if (th > t_min && th <= t_max) {
      *t = th;
      *n = (oc + th * d) / s.radius;
      return true;
    }
  }
  return false;
}

bool IntersectPrimitive(const Primitive& p, const Vector3d& o, const Vector3d& d,
                        const Vector3d& inv_d, double t_min, double t_max, double* t, Vector3d* n) {
  switch (p.kind) {
    case Primitive::Kind::kBox:
      return IntersectBox(p, o, inv_d, t_min, t_max, t, n);
    case Primitive::Kind::kCylinder:
      return IntersectCylinder(p, o, d, t_min, t_max, t, n);
    case Primitive::Kind::kSphere:
      return IntersectSphere(p, o, d, t_min, t_max, t, n);
  }
  return false;
}

double DistanceToPrimitive(const Primitive& p, const Vector3d& x) {
  switch (p.kind) {
    case Primitive::Kind::kBox: {
      const Vector3d out = (p.lo - x).cwiseMax(x - p.hi);
      if ((out.array() > 0.0).any()) return out.cwiseMax(0.0).norm();
      return -out.maxCoeff();  // inside: distance to the nearest face
    }
    case Primitive::Kind::kCylinder: {
      const double dr = (x.head<2>() - p.lo.head<2>()).norm() - p.radius;
      const double dz = std::max(p.lo.z() - x.z(), x.z() - p.hi.z());
      if (dr > 0.0 || dz > 0.0) return std::hypot(std::max(dr, 0.0), std::max(dz, 0.0));
      return std::min(-dr, -dz);
    }
    case Primitive::Kind::kSphere:
      return std::abs((x - p.lo).norm() - p.radius);
  }
  return kInf;
}

// Bounding box of a primitive in world coordinates.
Eigen::AlignedBox3d Bounds(const Primitive& p) {
  if (p.kind == Primitive::Kind::kBox) return {p.lo, p.hi};
  if (p.kind == Primitive::Kind::kCylinder) {
    return {Vector3d(p.lo.x() - p.radius, p.lo.y() - p.radius, p.lo.z()),
            Vector3d(p.lo.x() + p.radius, p.lo.y() + p.radius, p.hi.z())};
  }
  const Vector3d r = Vector3d::Constant(p.radius);
  return {p.lo - r, p.lo + r};
}

// ------------------------------------------------------------------ scene generation

Primitive MakeBox(const Vector3d& lo, const Vector3d& hi, MaterialId m,
                  SurfacePattern pattern = SurfacePattern::kUniform) {
  Primitive p;
  p.kind = Primitive::Kind::kBox;
  p.lo = lo;
  p.hi = hi;
  p.material = m;
  p.pattern = pattern;
  return p;
}

Primitive MakeCylinder(const Vector2d& c, double r, double z0, double z1, MaterialId m) {
  Primitive p;
  p.kind = Primitive::Kind::kCylinder;
  p.lo = Vector3d(c.x(), c.y(), z0);
  p.hi = Vector3d(c.x(), c.y(), z1);
  p.radius = r;
  p.material = m;
  return p;
}

Primitive MakeSphere(const Vector3d& c, double r, MaterialId m) {
  Primitive p;
  p.kind = Primitive::Kind::kSphere;
  p.lo = c;
  p.hi = c;
  p.radius = r;
  p.material = m;
  return p;
}

// One side of a block, as a kerb line with an inward direction. Positions along the side are
// `along` in [begin, end]; `Point(along, inward)` gives world xy.
struct BlockSide {
  int axis;       // 0: the side runs along x, 1: along y
  double line;    // kerb coordinate on the other axis
  double inward;  // +1 / -1: direction into the block on the other axis
  double begin, end;
  int facade_face;  // face index of a building facing this street

  Vector2d Point(double along, double in) const {
    return axis == 0 ? Vector2d(along, line + inward * in) : Vector2d(line + inward * in, along);
  }
  // Axis-aligned xy box spanning [a0, a1] along the side and [i0, i1] inward.
  std::pair<Vector2d, Vector2d> Rect(double a0, double a1, double i0, double i1) const {
    const Vector2d p = Point(a0, i0), q = Point(a1, i1);
    return {p.cwiseMin(q), p.cwiseMax(q)};
  }
};

std::vector<BlockSide> BlockSides(const SyntheticSceneOptions& o, int i, int j) {
  const double hw = 0.5 * o.road_width_m, P = o.block_size_m;
  const double x0 = i * P + hw, x1 = (i + 1) * P - hw, y0 = j * P + hw, y1 = (j + 1) * P - hw;
  return {{0, y0, +1.0, x0, x1, 2},
          {0, y1, -1.0, x0, x1, 3},
          {1, x0, +1.0, y0, y1, 0},
          {1, x1, -1.0, y0, y1, 1}};
}

Vector3f FacadeTint(Rng& rng) {
  const float v = static_cast<float>(rng.Uniform(0.8, 1.2));
  return Vector3f(v * rng.Uniform(0.92, 1.08), v, v * rng.Uniform(0.92, 1.08));
}

void AddBuilding(SyntheticScene& scene, Rng& rng, const SyntheticSceneOptions& o,
                 const BlockSide& side, double a0, double a1) {
  const double setback = rng.Bernoulli(0.3) ? rng.Uniform(1.8, 3.0) : rng.Uniform(0.0, 0.4);
  const double in0 = o.sidewalk_width_m + setback;
  const double depth = rng.Uniform(o.building_depth_min_m, o.building_depth_max_m);
  const double height = rng.Uniform(o.building_height_min_m, o.building_height_max_m);
  const auto [lo, hi] = side.Rect(a0, a1, in0, in0 + depth);
  static const MaterialId kFacadeMaterials[] = {
      MaterialId::kBrickFacade, MaterialId::kPlasterFacade, MaterialId::kConcreteFacade,
      MaterialId::kDarkCladding};
  Primitive b = MakeBox(Vector3d(lo.x(), lo.y(), o.kerb_height_m),
                        Vector3d(hi.x(), hi.y(), o.kerb_height_m + height),
                        kFacadeMaterials[rng.Int(4)], SurfacePattern::kFacade);
  b.albedo_scale = FacadeTint(rng);
  b.nir_scale = static_cast<float>(rng.Uniform(0.85, 1.15));
  FacadeDetail f;
  f.floor_height_m = rng.Uniform(2.8, 3.6);
  f.window_width_m = rng.Uniform(0.9, 1.8);
  f.window_height_m = rng.Uniform(1.2, 1.7);
  f.window_spacing_m = f.window_width_m + rng.Uniform(0.9, 2.2);
  f.sill_height_m = rng.Uniform(0.7, 1.0);
  f.shop_front = rng.Bernoulli(0.35);
  f.door_face = side.facade_face;
  f.door_u_m = rng.Uniform(0.8, std::max(0.9, a1 - a0 - 2.0));
  b.detail = scene.AddFacade(f);
  scene.AddPrimitive(b);
  if (setback > 1.5 && rng.Bernoulli(o.hedge_probability)) {
    const auto [hlo, hhi] = side.Rect(a0 + 0.5, a1 - 0.5, in0 - 0.9, in0 - 0.1);
    scene.AddPrimitive(MakeBox(Vector3d(hlo.x(), hlo.y(), o.kerb_height_m),
                               Vector3d(hhi.x(), hhi.y(), o.kerb_height_m + rng.Uniform(0.8, 1.3)),
                               MaterialId::kFoliage));
  }
}

void AddBuildingRow(SyntheticScene& scene, Rng& rng, const SyntheticSceneOptions& o,
                    const BlockSide& side, double begin, double end) {
  double a = begin + rng.Uniform(0.0, o.building_gap_max_m);
  while (a + o.building_width_min_m <= end) {
    const double w = std::min(rng.Uniform(o.building_width_min_m, o.building_width_max_m), end - a);
    AddBuilding(scene, rng, o, side, a, a + w);
    a += w + (rng.Bernoulli(0.5) ? 0.0 : rng.Uniform(0.0, o.building_gap_max_m));
  }
}

void AddTree(SyntheticScene& scene, Rng& rng, const SyntheticSceneOptions& o, const Vector2d& c) {
  const double trunk_h = rng.Uniform(2.2, 3.4);
  scene.AddPrimitive(MakeCylinder(c, rng.Uniform(0.12, 0.2), o.kerb_height_m,
                                  o.kerb_height_m + trunk_h, MaterialId::kTreeTrunk));
  const double r = rng.Uniform(1.3, 2.3);
  const int blobs = 1 + rng.Int(3);
  for (int k = 0; k < blobs; ++k) {
    const Vector3d offset(rng.Uniform(-0.5, 0.5) * r, rng.Uniform(-0.5, 0.5) * r,
                          rng.Uniform(0.5, 1.0) * r);
    Primitive s = MakeSphere(Vector3d(c.x(), c.y(), o.kerb_height_m + trunk_h) + offset,
                             r * rng.Uniform(0.7, 1.0), MaterialId::kFoliage);
    s.albedo_scale = Vector3f::Constant(static_cast<float>(rng.Uniform(0.8, 1.25)));
    scene.AddPrimitive(s);
  }
}

void AddStreetlight(SyntheticScene& scene, const SyntheticSceneOptions& o, const BlockSide& side,
                    double along) {
  const double z0 = o.kerb_height_m, h = 7.0;
  scene.AddPrimitive(
      MakeCylinder(side.Point(along, 0.5), 0.09, z0, z0 + h, MaterialId::kPoleMetal));
  const auto [alo, ahi] = side.Rect(along - 0.05, along + 0.05, -1.6, 0.5);
  scene.AddPrimitive(MakeBox(Vector3d(alo.x(), alo.y(), z0 + h - 0.2),
                             Vector3d(ahi.x(), ahi.y(), z0 + h - 0.1), MaterialId::kPoleMetal));
  const auto [llo, lhi] = side.Rect(along - 0.2, along + 0.2, -1.7, -1.1);
  scene.AddPrimitive(MakeBox(Vector3d(llo.x(), llo.y(), z0 + h - 0.35),
                             Vector3d(lhi.x(), lhi.y(), z0 + h - 0.1), MaterialId::kPoleMetal));
}

// A sign at a block corner facing the traffic that approaches the intersection on its right.
void AddSign(SyntheticScene& scene, Rng& rng, const SyntheticSceneOptions& o, const Vector2d& post,
             int front_face) {
  const double z0 = o.kerb_height_m;
  scene.AddPrimitive(MakeCylinder(post, 0.035, z0, z0 + 2.75, MaterialId::kPoleMetal));
  SignDetail s;
  s.front_face = front_face;
  static const Vector3f kColors[] = {
      {0.55f, 0.03f, 0.03f}, {0.03f, 0.12f, 0.45f}, {0.65f, 0.50f, 0.02f}};
  s.color = kColors[rng.Int(3)];
  s.symbol = rng.Int(3);
  const bool normal_x = front_face <= 1;
  const double sx = normal_x ? 0.02 : 0.35, sy = normal_x ? 0.35 : 0.02;
  const double shift = (front_face % 2 == 1 ? 1.0 : -1.0) * 0.06;  // plate in front of the post
  const Vector2d c = post + (normal_x ? Vector2d(shift, 0) : Vector2d(0, shift));
  Primitive plate = MakeBox(Vector3d(c.x() - sx, c.y() - sy, z0 + 2.05),
                            Vector3d(c.x() + sx, c.y() + sy, z0 + 2.75), MaterialId::kSignBack,
                            SurfacePattern::kSign);
  plate.detail = scene.AddSign(s);
  scene.AddPrimitive(plate);
}

// A parked car of length len centred at `along` in the parking strip of `side`'s street.
void AddCar(SyntheticScene& scene, Rng& rng, const SyntheticSceneOptions& o, const BlockSide& side,
            double along, double len) {
  static const Vector3f kPaints[] = {
      {0.75f, 0.75f, 0.75f}, {0.03f, 0.03f, 0.035f}, {0.40f, 0.41f, 0.43f}, {0.50f, 0.04f, 0.04f},
      {0.04f, 0.08f, 0.35f}, {0.12f, 0.12f, 0.13f},  {0.35f, 0.30f, 0.20f}};
  const Vector3f paint = kPaints[rng.Int(7)];
  const float nir = static_cast<float>(rng.Uniform(0.12, 0.7));  // independent of the colour
  const double c_in = -1.1;  // centre 0.2 m from the kerb, in the road
  auto box = [&](double a0, double a1, double i0, double i1, double z0, double z1, MaterialId m,
                 SurfacePattern pat) {
    const auto [lo, hi] = side.Rect(along + a0, along + a1, c_in + i0, c_in + i1);
    Primitive p = MakeBox(Vector3d(lo.x(), lo.y(), z0), Vector3d(hi.x(), hi.y(), z1), m, pat);
    if (m == MaterialId::kCarPaint) p.albedo_scale = paint, p.nir_scale = nir;
    scene.AddPrimitive(p);
  };
  const double h = 0.5 * len;
  const double body_top = rng.Uniform(0.85, 1.0), roof = body_top + rng.Uniform(0.42, 0.55);
  box(-h, h, -0.9, 0.9, 0.28, body_top, MaterialId::kCarPaint, SurfacePattern::kUniform);
  box(-0.3 * len, 0.22 * len, -0.78, 0.78, body_top, roof, MaterialId::kCarPaint,
      SurfacePattern::kCarCabin);
  for (double wa : {-h + 0.75, h - 0.75}) {
    for (double wi : {-0.9, 0.68}) {
      box(wa - 0.31, wa + 0.31, wi, wi + 0.22, 0.0, 0.62, MaterialId::kTire,
          SurfacePattern::kUniform);
    }
  }
  for (double pa : {-h - 0.02, h}) {
    box(pa, pa + 0.02, -0.26, 0.26, 0.45, 0.57, MaterialId::kLicensePlate,
        SurfacePattern::kUniform);
  }
}

void AddSideFurniture(SyntheticScene& scene, Rng& rng, const SyntheticSceneOptions& o,
                      const BlockSide& side) {
  const double begin = side.begin + 6.0, end = side.end - 6.0;
  if (o.streetlight_spacing_m > 0) {
    for (double a = begin + rng.Uniform(0, o.streetlight_spacing_m); a < end;
         a += o.streetlight_spacing_m * rng.Uniform(0.9, 1.1)) {
      AddStreetlight(scene, o, side, a);
    }
  }
  if (o.tree_spacing_m > 0) {
    for (double a = begin + rng.Uniform(0, o.tree_spacing_m); a < end;
         a += o.tree_spacing_m * rng.Uniform(0.8, 1.2)) {
      if (rng.Bernoulli(0.8)) AddTree(scene, rng, o, side.Point(a, 1.2));
    }
  }
  // Parking slots, clear of the crosswalks and stop lines near the intersections.
  constexpr double kSlot = 6.5;
  for (double a = side.begin + 6.0 + 0.5 * kSlot; a + 0.5 * kSlot < side.end - 6.0; a += kSlot) {
    if (rng.Bernoulli(o.parked_car_probability)) {
      AddCar(scene, rng, o, side, a + rng.Uniform(-0.5, 0.5), rng.Uniform(3.9, 4.7));
    }
  }
}

void AddBlock(SyntheticScene& scene, Rng& rng, const SyntheticSceneOptions& o, int i, int j) {
  const double hw = 0.5 * o.road_width_m, P = o.block_size_m;
  scene.AddPrimitive(MakeBox(Vector3d(i * P + hw, j * P + hw, 0.0),
                             Vector3d((i + 1) * P - hw, (j + 1) * P - hw, o.kerb_height_m),
                             MaterialId::kSidewalk, SurfacePattern::kPlinth));
  const std::vector<BlockSide> sides = BlockSides(o, i, j);
  const double sw = o.sidewalk_width_m;
  for (int s = 0; s < 4; ++s) {
    const BlockSide& side = sides[s];
    // x-running rows take the corners; y-running rows fit between them.
    const double inset = side.axis == 0 ? sw : sw + o.building_depth_max_m;
    AddBuildingRow(scene, rng, o, side, side.begin + inset, side.end - inset);
    AddSideFurniture(scene, rng, o, side);
  }
  // Corner signs (see AddSign): SW faces +x, SE +y, NE -x, NW -y.
  const Vector2d corners[4] = {
      sides[0].Point(sides[0].begin + 1.0, 1.0), sides[0].Point(sides[0].end - 1.0, 1.0),
      sides[1].Point(sides[1].end - 1.0, 1.0), sides[1].Point(sides[1].begin + 1.0, 1.0)};
  const int faces[4] = {1, 3, 0, 2};
  for (int c = 0; c < 4; ++c) {
    if (rng.Bernoulli(o.sign_probability)) AddSign(scene, rng, o, corners[c], faces[c]);
  }
}

}  // namespace

// ------------------------------------------------------------------ hashing

std::uint64_t HashCombine(std::uint64_t a, std::uint64_t b) { return SplitMix(a ^ SplitMix(b)); }

double HashUniform(std::uint64_t key) {
  return static_cast<double>(SplitMix(key) >> 11) * (1.0 / 9007199254740992.0);
}

double HashGaussian(std::uint64_t key) {
  // Box-Muller on two independent uniforms; u1 in (0, 1].
  const double u1 = 1.0 - HashUniform(key), u2 = HashUniform(key ^ 0x5bd1e995ULL);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
}

const MaterialInfo& GetMaterialInfo(MaterialId id) {
  const int i = static_cast<int>(id);
  if (i < 0 || i >= kNumMaterials) throw std::invalid_argument("GetMaterialInfo: bad material id");
  return kMaterials[i];
}

void SyntheticSceneOptions::Check() const {
  auto positive = [](double v, const char* name) {
    if (!(v > 0.0) || !std::isfinite(v)) {
      throw std::invalid_argument(std::string("scene.") + name + " must be positive");
    }
  };
  auto probability = [](double v, const char* name) {
    if (!(v >= 0.0 && v <= 1.0)) {
      throw std::invalid_argument(std::string("scene.") + name + " must be in [0, 1]");
    }
  };
  positive(road_width_m, "road_width_m");
  positive(lane_width_m, "lane_width_m");
  positive(sidewalk_width_m, "sidewalk_width_m");
  positive(kerb_height_m, "kerb_height_m");
  positive(grid_cell_m, "grid_cell_m");
  positive(building_height_min_m, "building_height_min_m");
  positive(building_width_min_m, "building_width_min_m");
  positive(building_depth_min_m, "building_depth_min_m");
  if (lane_width_m > 0.5 * road_width_m - 2.0) {
    throw std::invalid_argument(
        "scene.lane_width_m leaves no parking strip (needs <= road_width_m / 2 - 2)");
  }
  if (block_size_m < road_width_m + 2.0 * (sidewalk_width_m + building_depth_max_m) + 4.0 ||
      block_size_m < road_width_m + 2.0 * 12.0) {
    throw std::invalid_argument(
        "scene.block_size_m too small for the road, sidewalks and building depth");
  }
  if (building_height_max_m < building_height_min_m) {
    throw std::invalid_argument("scene.building_height_max_m < building_height_min_m");
  }
  if (building_width_max_m < building_width_min_m) {
    throw std::invalid_argument("scene.building_width_max_m < building_width_min_m");
  }
  if (building_depth_max_m < building_depth_min_m) {
    throw std::invalid_argument("scene.building_depth_max_m < building_depth_min_m");
  }
  if (building_gap_max_m < 0 || tree_spacing_m < 0 || streetlight_spacing_m < 0) {
    throw std::invalid_argument(
        "scene: building_gap_max_m / tree_spacing_m / "
        "streetlight_spacing_m must be >= 0");
  }
  if ((tree_spacing_m > 0 && tree_spacing_m < 2.0) ||
      (streetlight_spacing_m > 0 && streetlight_spacing_m < 2.0)) {
    throw std::invalid_argument("scene: tree_spacing_m / streetlight_spacing_m must be 0 or >= 2");
  }
  probability(sign_probability, "sign_probability");
  probability(parked_car_probability, "parked_car_probability");
  probability(hedge_probability, "hedge_probability");
  probability(puddle_probability, "puddle_probability");
  probability(patch_probability, "patch_probability");
}

// ------------------------------------------------------------------ SyntheticScene

SyntheticScene::SyntheticScene(const SyntheticSceneOptions& options, std::uint64_t seed)
    : options_(options), seed_(seed), cell_m_(options.grid_cell_m) {
  options_.Check();
}

SyntheticScene SyntheticScene::Generate(const SyntheticSceneOptions& options, std::uint64_t seed,
                                        const Eigen::AlignedBox2d& region) {
  SyntheticScene scene(options, seed);
  if (region.isEmpty()) throw std::invalid_argument("SyntheticScene::Generate: empty region");
  const double P = options.block_size_m;
  const int i0 = static_cast<int>(std::floor(region.min().x() / P));
  const int i1 = static_cast<int>(std::floor(region.max().x() / P));
  const int j0 = static_cast<int>(std::floor(region.min().y() / P));
  const int j1 = static_cast<int>(std::floor(region.max().y() / P));
  for (int j = j0; j <= j1; ++j) {
    for (int i = i0; i <= i1; ++i) {
      // Each block has its own generator, so a block does not change when the region grows.
      Rng rng(HashCombine(
          seed, HashCombine(static_cast<std::uint64_t>(i) * 7919u, static_cast<std::uint64_t>(j))));
      AddBlock(scene, rng, options, i, j);
    }
  }
  scene.BuildIndex();
  return scene;
}

int SyntheticScene::AddPrimitive(const Primitive& primitive) {
  if (primitive.kind != Primitive::Kind::kBox && !(primitive.radius > 0.0)) {
    throw std::invalid_argument("SyntheticScene::AddPrimitive: radius must be positive");
  }
  if (primitive.kind == Primitive::Kind::kBox &&
      !(primitive.lo.array() < primitive.hi.array()).all()) {
    throw std::invalid_argument("SyntheticScene::AddPrimitive: box needs lo < hi");
  }
  primitives_.push_back(primitive);
  indexed_ = false;
  return static_cast<int>(primitives_.size()) - 1;
}

int SyntheticScene::AddFacade(const FacadeDetail& facade) {
  facades_.push_back(facade);
  return static_cast<int>(facades_.size()) - 1;
}

int SyntheticScene::AddSign(const SignDetail& sign) {
  signs_.push_back(sign);
  return static_cast<int>(signs_.size()) - 1;
}

void SyntheticScene::BuildIndex() {
  indexed_ = true;
  nx_ = ny_ = 0;
  cell_begin_.assign(1, 0);
  cell_items_.clear();
  cell_top_.clear();
  max_height_m_ = 0.0;
  if (primitives_.empty()) return;
  Eigen::AlignedBox3d all;
  for (const Primitive& p : primitives_) all.extend(Bounds(p));
  max_height_m_ = all.max().z();
  grid_origin_ = all.min().head<2>() - Vector2d::Constant(1e-3);
  const Vector2d extent = all.max().head<2>() - grid_origin_ + Vector2d::Constant(1e-3);
  nx_ = std::max(1, static_cast<int>(std::ceil(extent.x() / cell_m_)));
  ny_ = std::max(1, static_cast<int>(std::ceil(extent.y() / cell_m_)));
  std::vector<std::vector<int>> cells(static_cast<std::size_t>(nx_) * ny_);
  cell_top_.assign(cells.size(), 0.0f);
  for (int k = 0; k < static_cast<int>(primitives_.size()); ++k) {
    const Eigen::AlignedBox3d b = Bounds(primitives_[k]);
    const int ia =
        std::clamp(static_cast<int>((b.min().x() - grid_origin_.x()) / cell_m_), 0, nx_ - 1);
    const int ib =
        std::clamp(static_cast<int>((b.max().x() - grid_origin_.x()) / cell_m_), 0, nx_ - 1);
    const int ja =
        std::clamp(static_cast<int>((b.min().y() - grid_origin_.y()) / cell_m_), 0, ny_ - 1);
    const int jb =
        std::clamp(static_cast<int>((b.max().y() - grid_origin_.y()) / cell_m_), 0, ny_ - 1);
    for (int j = ja; j <= jb; ++j) {
      for (int i = ia; i <= ib; ++i) {
        const std::size_t c = static_cast<std::size_t>(j) * nx_ + i;
        cells[c].push_back(k);
        cell_top_[c] = std::max(cell_top_[c], static_cast<float>(b.max().z()));
      }
    }
  }
  cell_begin_.reserve(cells.size() + 1);
  for (const auto& c : cells) {
    cell_items_.insert(cell_items_.end(), c.begin(), c.end());
    cell_begin_.push_back(static_cast<int>(cell_items_.size()));
  }
}

bool SyntheticScene::ClipToGrid(const Vector3d& o, const Vector3d& d, double* t0,
                                double* t1) const {
  for (int k = 0; k < 2 && *t0 <= *t1; ++k) {
    const double lo = grid_origin_[k], hi = lo + (k == 0 ? nx_ : ny_) * cell_m_;
    if (std::abs(d[k]) < 1e-15) {
      if (o[k] < lo || o[k] > hi) return false;
      continue;
    }
    double ta = (lo - o[k]) / d[k], tb = (hi - o[k]) / d[k];
    if (ta > tb) std::swap(ta, tb);
    *t0 = std::max(*t0, ta);
    *t1 = std::min(*t1, tb);
  }
  return nx_ > 0 && *t0 <= *t1;
}

// 2D DDA through the grid cells (Amanatides & Woo 1987) over t in [t0, t1], testing each cell's
// primitives; cells whose tallest primitive lies below the ray's segment are skipped.
template <bool kAnyHit>
bool SyntheticScene::MarchGrid(const Vector3d& o, const Vector3d& d, double t_min, double t0,
                               double t1, RayHit* best) const {
  const Vector3d inv_d = d.cwiseInverse();
  const Vector3d entry = o + t0 * d;
  int ci = std::clamp(static_cast<int>((entry.x() - grid_origin_.x()) / cell_m_), 0, nx_ - 1);
  int cj = std::clamp(static_cast<int>((entry.y() - grid_origin_.y()) / cell_m_), 0, ny_ - 1);
  const int si = d.x() > 0 ? 1 : -1, sj = d.y() > 0 ? 1 : -1;
  auto next_t = [&](int k, int c, int s) {
    if (std::abs(d[k]) < 1e-15) return kInf;
    return (grid_origin_[k] + (c + (s > 0 ? 1 : 0)) * cell_m_ - o[k]) / d[k];
  };
  double tx = next_t(0, ci, si), ty = next_t(1, cj, sj);
  const double dtx = std::abs(cell_m_ / d.x()), dty = std::abs(cell_m_ / d.y());
  double t_enter = t0;
  bool found = false;
  while (true) {
    const double t_exit = std::min({tx, ty, t1});
    const int c = cj * nx_ + ci;
    if (std::min(o.z() + d.z() * t_enter, o.z() + d.z() * t_exit) <= cell_top_[c]) {
      for (int k = cell_begin_[c]; k < cell_begin_[c + 1]; ++k) {
        double t;
        Vector3d n;
        const int pi = cell_items_[k];
        if (IntersectPrimitive(primitives_[pi], o, d, inv_d, t_min, best->t, &t, &n)) {
          if (kAnyHit) return true;
          best->t = t, best->primitive = pi, best->normal = n, found = true;
        }
      }
    }
    if (best->t <= t_exit || t_exit >= t1) break;
    if (tx < ty) {
      ci += si, t_enter = tx, tx += dtx;
      if (ci < 0 || ci >= nx_) break;
    } else {
      cj += sj, t_enter = ty, ty += dty;
      if (cj < 0 || cj >= ny_) break;
    }
  }
  return found;
}

// The ground plane and the scene's top bound the ray; the grid does the rest.
template <bool kAnyHit>
bool SyntheticScene::Traverse(const Vector3d& o, const Vector3d& d, double t_min, double t_max,
                              RayHit* hit) const {
  if (!indexed_) throw std::logic_error("SyntheticScene: BuildIndex() not called");
  RayHit best;
  best.t = t_max;
  bool found = false;
  if (d.z() < 0.0) {
    const double tg = -o.z() / d.z();
    if (tg > t_min && tg <= best.t) {
      if (kAnyHit) return true;
      best.t = tg, best.primitive = -1, best.normal = Vector3d::UnitZ(), found = true;
    }
  }
  double t0 = t_min, t1 = best.t;
  if (d.z() > 0.0) {
    t1 = std::min(t1, (max_height_m_ - o.z()) / d.z());
  } else if (o.z() > max_height_m_) {  // from above everything: start where the ray comes down
    t0 = d.z() < 0.0 ? std::max(t0, (max_height_m_ - o.z()) / d.z()) : kInf;
  }
  if (ClipToGrid(o, d, &t0, &t1)) found = MarchGrid<kAnyHit>(o, d, t_min, t0, t1, &best) || found;
  if (kAnyHit || !found) return found;
  *hit = best;
  return true;
}

bool SyntheticScene::Intersect(const Vector3d& origin, const Vector3d& dir, double t_min,
                               double t_max, RayHit* hit) const {
  return Traverse<false>(origin, dir, t_min, t_max, hit);
}

bool SyntheticScene::Occluded(const Vector3d& origin, const Vector3d& dir, double t_min,
                              double t_max) const {
  return Traverse<true>(origin, dir, t_min, t_max, nullptr);
}

double SyntheticScene::DistanceToSurface(const Vector3d& p, double max_search_m) const {
  if (!indexed_) throw std::logic_error("SyntheticScene: BuildIndex() not called");
  double best = std::min(max_search_m, std::abs(p.z()));
  if (nx_ == 0) return best;
  const Vector2d lo = (p.head<2>() - grid_origin_ - Vector2d::Constant(max_search_m)) / cell_m_;
  const Vector2d hi = (p.head<2>() - grid_origin_ + Vector2d::Constant(max_search_m)) / cell_m_;
  const int ia = std::max(0, static_cast<int>(std::floor(lo.x())));
  const int ib = std::min(nx_ - 1, static_cast<int>(std::floor(hi.x())));
  const int ja = std::max(0, static_cast<int>(std::floor(lo.y())));
  const int jb = std::min(ny_ - 1, static_cast<int>(std::floor(hi.y())));
  for (int j = ja; j <= jb; ++j) {
    for (int i = ia; i <= ib; ++i) {
      const int c = j * nx_ + i;
      for (int k = cell_begin_[c]; k < cell_begin_[c + 1]; ++k) {
        best = std::min(best, DistanceToPrimitive(primitives_[cell_items_[k]], p));
      }
    }
  }
  return best;
}

// ------------------------------------------------------------------ materials and textures

MaterialId SyntheticScene::RoadSurface(double x, double y) const {
  const std::uint64_t s = HashCombine(seed_, 0xA5F3ULL);
  {  // puddles: one candidate ellipse per 10 m cell
    const double cx = std::floor(x / 10.0), cy = std::floor(y / 10.0);
    const std::uint64_t h = HashCombine(s, HashCombine(static_cast<std::uint64_t>(cx) + 1,
                                                       static_cast<std::uint64_t>(cy) * 31 + 7));
    if (HashUniform(h) < options_.puddle_probability) {
      const double px = 10.0 * cx + 2.0 + 6.0 * HashUniform(h + 1);
      const double py = 10.0 * cy + 2.0 + 6.0 * HashUniform(h + 2);
      const double ra = 0.6 + 1.4 * HashUniform(h + 3), rb = 0.4 + 0.8 * HashUniform(h + 4);
      const double ex = (x - px) / ra, ey = (y - py) / rb;
      if (ex * ex + ey * ey < 1.0) return MaterialId::kWetAsphalt;
    }
  }
  {  // repair patches: one candidate rectangle per 8 m cell
    const double cx = std::floor(x / 8.0), cy = std::floor(y / 8.0);
    const std::uint64_t h = HashCombine(
        s + 1,
        HashCombine(static_cast<std::uint64_t>(cx) + 3, static_cast<std::uint64_t>(cy) * 17 + 5));
    if (HashUniform(h) < options_.patch_probability) {
      const double px = 8.0 * cx + 1.0 + 3.0 * HashUniform(h + 1);
      const double py = 8.0 * cy + 1.0 + 3.0 * HashUniform(h + 2);
      const double w = 1.0 + 3.0 * HashUniform(h + 3), l = 0.8 + 2.5 * HashUniform(h + 4);
      if (x >= px && x <= px + w && y >= py && y <= py + l) return MaterialId::kAsphaltPatch;
    }
  }
  return MaterialId::kAsphalt;
}

// Road markings follow from the street grid: crosswalks and stop lines before each intersection,
// a dashed centre line and solid lines between the lanes and the parking strips.
MaterialId SyntheticScene::GroundMaterial(double x, double y) const {
  const double P = options_.block_size_m, hw = 0.5 * options_.road_width_m;
  const double dx = x - std::round(x / P) * P, dy = y - std::round(y / P) * P;
  const bool on_ns = std::abs(dx) < hw, on_ew = std::abs(dy) < hw;
  if (!on_ns && !on_ew) return MaterialId::kGrass;
  if (on_ns && on_ew) return RoadSurface(x, y);
  const double along = std::abs(on_ew ? dx : dy), across = on_ew ? dy : dx;
  const double lane = options_.lane_width_m;
  bool paint = false;
  if (along >= hw + 1.0 && along <= hw + 4.0) {
    paint = std::abs(across) < hw - 0.3 && PositiveMod(across + hw, 1.0) < 0.5;
  } else if (along >= hw + 4.5 && along <= hw + 4.9) {
    paint = std::abs(across) < lane;
  } else if (along > hw + 4.9) {
    paint = (std::abs(across) < 0.075 && PositiveMod(along, 6.0) < 3.0) ||
            std::abs(std::abs(across) - lane) < 0.075;
  }
  return paint ? MaterialId::kLanePaint : RoadSurface(x, y);
}

MaterialId SyntheticScene::PatternMaterial(const Primitive& prim, const Vector3d& p,
                                           const Vector3d& n) const {
  const int face = FaceIndex(n);
  switch (prim.pattern) {
    case SurfacePattern::kUniform:
      return prim.material;
    case SurfacePattern::kPlinth: {
      if (face != 5) return MaterialId::kKerb;
      const double edge = std::min(
          {p.x() - prim.lo.x(), prim.hi.x() - p.x(), p.y() - prim.lo.y(), prim.hi.y() - p.y()});
      return edge < options_.sidewalk_width_m ? MaterialId::kSidewalk : MaterialId::kGrass;
    }
    case SurfacePattern::kCarCabin:
      return face == 5 ? prim.material : MaterialId::kCarGlass;
    case SurfacePattern::kSign:
      return face == signs_[prim.detail].front_face ? MaterialId::kSignFace : prim.material;
    case SurfacePattern::kFacade:
      break;
  }
  if (face >= 4) return MaterialId::kRoof;
  const FacadeDetail& f = facades_[prim.detail];
  double u, width;
  FaceCoords(prim, face, p, &u, &width);
  const double v = p.z() - prim.lo.z(), height = prim.hi.z() - prim.lo.z();
  auto in_frame = [&](double a, double b, double w, double h) {
    return a < f.frame_m || a > w - f.frame_m || b < f.frame_m || b > h - f.frame_m;
  };
  if (face == f.door_face && u >= f.door_u_m && u <= f.door_u_m + 1.2 && v <= 2.3) {
    return in_frame(u - f.door_u_m, v, 1.2, 2.3 + f.frame_m) ? MaterialId::kWindowFrame
                                                             : MaterialId::kDoor;
  }
  const int floor = static_cast<int>(v / f.floor_height_m);
  if ((floor + 1) * f.floor_height_m > height - 0.3) return prim.material;
  double ww = f.window_width_m, wh = f.window_height_m, spacing = f.window_spacing_m;
  double v0 = f.sill_height_m;
  if (floor == 0 && f.shop_front) ww = 2.6, wh = 2.0, spacing = 3.6, v0 = 0.4;
  const int count = static_cast<int>((width - 0.6) / spacing);
  if (count <= 0) return prim.material;
  const double offset = 0.5 * (width - count * spacing);
  const int col = static_cast<int>(std::floor((u - offset) / spacing));
  if (col < 0 || col >= count) return prim.material;
  const double uu = u - offset - col * spacing - 0.5 * (spacing - ww);
  const double vv = v - floor * f.floor_height_m - v0;
  if (uu < 0 || uu > ww || vv < 0 || vv > wh) return prim.material;
  return in_frame(uu, vv, ww, wh) ? MaterialId::kWindowFrame : MaterialId::kWindowGlass;
}

// Textures: the camera's (albedo) and the LiDAR's (NIR) come from different noise fields, scales
// and patterns, so image texture does not predict intensity texture.
void SyntheticScene::ApplyTexture(const Primitive* prim, const Vector3d& p, const Vector3d& n,
                                  SurfaceSample* s) const {
  const Vector2d uv = TexCoords(p, n);
  const Vector3d center = prim ? Vector3d(0.5 * (prim->lo + prim->hi)) : p;
  const std::uint64_t vis = HashCombine(seed_, 101), nir = HashCombine(seed_, 202);
  auto vis_scale = [&](float f) { s->albedo *= f; };
  auto nir_noise = [&](double scale, float amp) {
    s->nir_reflectivity *=
        1.0f + amp * (2.0f * ValueNoise(uv.x() / scale, uv.y() / scale, nir) - 1.0f);
  };
  switch (s->material) {
    case MaterialId::kAsphalt:
    case MaterialId::kAsphaltPatch:
    case MaterialId::kWetAsphalt:
      vis_scale(0.65f + 0.7f * Fbm(uv / 0.45, vis));
      nir_noise(2.3, 0.25f);
      break;
    case MaterialId::kLanePaint:
      vis_scale(0.8f + 0.3f * Fbm(uv / 0.3, vis));
      nir_noise(1.5, 0.15f);
      break;
    case MaterialId::kSidewalk:
      vis_scale(TileScale(uv, vis));
      nir_noise(3.0, 0.1f);
      break;
    case MaterialId::kGrass:
    case MaterialId::kFoliage:
      vis_scale(0.5f + 1.0f * Fbm(uv / 0.3, vis));
      nir_noise(0.9, 0.3f);
      break;
    case MaterialId::kBrickFacade:
      s->albedo = BrickAlbedo(uv, s->albedo, vis);
      nir_noise(4.0, 0.1f);
      break;
    case MaterialId::kPlasterFacade:
      vis_scale(0.8f + 0.3f * Fbm(uv / 1.7, vis));
      break;
    case MaterialId::kConcreteFacade:
      if (PositiveMod(uv.x(), 3.0) < 0.03 || PositiveMod(uv.y(), 1.5) < 0.03)
        vis_scale(0.6f);
      else
        vis_scale(0.75f + 0.5f * Fbm(uv / 0.6, vis));
      nir_noise(2.0, 0.15f);
      break;
    case MaterialId::kDarkCladding:
      if (PositiveMod(uv.x(), 1.5) < 0.025 || PositiveMod(uv.y(), 0.75) < 0.025) vis_scale(3.0f);
      break;
    case MaterialId::kRoof:
    case MaterialId::kTreeTrunk:
      vis_scale(0.7f + 0.6f * Fbm(uv / 0.2, vis));
      nir_noise(1.0, 0.2f);
      break;
    case MaterialId::kSignFace:  // the print is transparent in near infrared: NIR stays uniform
      s->albedo = SignAlbedo(signs_[prim->detail], TexCoords(p - center, n) / 0.35);
      break;
    case MaterialId::kLicensePlate:
      if (PlateGlyph(TexCoords(p - center, n))) s->albedo = Vector3f::Constant(0.03f);
      break;
    default:
      break;
  }
  s->albedo = s->albedo.cwiseMax(0.0f).cwiseMin(1.0f);
  s->nir_reflectivity = std::clamp(s->nir_reflectivity, 0.0f, 1.0f);
}

SurfaceSample SyntheticScene::Shade(const Vector3d& p, const RayHit& hit) const {
  SurfaceSample s;
  const Primitive* prim = hit.primitive >= 0 ? &primitives_[hit.primitive] : nullptr;
  s.material = prim ? PatternMaterial(*prim, p, hit.normal) : GroundMaterial(p.x(), p.y());
  const MaterialInfo& info = GetMaterialInfo(s.material);
  s.albedo = info.albedo;
  s.nir_reflectivity = info.nir_reflectivity;
  s.retroreflectivity = info.retroreflectivity;
  s.specular = info.specular;
  s.lidar_dropout = info.lidar_dropout;
  s.range_jitter_m = info.range_jitter_m;
  if (prim && s.material == prim->material) {
    s.albedo = s.albedo.cwiseProduct(prim->albedo_scale);
    s.nir_reflectivity *= prim->nir_scale;
  }
  ApplyTexture(prim, p, hit.normal, &s);
  return s;
}

}  // namespace camreloc
