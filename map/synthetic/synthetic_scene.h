// Procedural street scene for the synthetic world: analytic primitives (ground plane, axis-aligned
// boxes, vertical cylinders, spheres) with materials, indexed by a uniform 2D grid for ray casting.
//
// World frame: x east, y north, z up, metres; the ground is the plane z = 0. Streets run along the
// lines x = i * block_size_m and y = j * block_size_m (a Manhattan grid); every block between them
// is a raised kerbed plinth carrying sidewalks, buildings and street furniture.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace camreloc {

// Material of a surface point. The numeric value is what the material side files store.
enum class MaterialId : std::uint8_t {
  kNone = 0,  // no surface (sky / no return)
  kAsphalt,
  kAsphaltPatch,  // repaired asphalt: darker for the camera, brighter for the LiDAR
  kWetAsphalt,    // puddle: sky reflection for the camera, near-black for the LiDAR
  kLanePaint,     // retroreflective road paint (lines, crosswalks, stop lines)
  kKerb,
  kSidewalk,  // paving tiles: tile joints seen by the camera only
  kGrass,     // dark for the camera, bright in near infrared
  kBrickFacade,
  kPlasterFacade,  // bright paint that absorbs near infrared
  kConcreteFacade,
  kDarkCladding,  // dark panels that reflect near infrared well
  kWindowGlass,   // sky reflection for the camera; dark and often no return for the LiDAR
  kWindowFrame,
  kDoor,
  kRoof,
  kPoleMetal,
  kSignFace,  // retroreflective sheeting: printed symbol for the camera, uniform bright LiDAR
  kSignBack,
  kCarPaint,  // colour per car; LiDAR reflectivity drawn independently of the colour
  kCarGlass,
  kTire,
  kLicensePlate,  // retroreflective
  kTreeTrunk,
  kFoliage,
  kCount
};
constexpr int kNumMaterials = static_cast<int>(MaterialId::kCount);

// Nominal properties of a material; textures and per-object variation modulate albedo and
// nir_reflectivity around these values (see SurfaceSample).
struct MaterialInfo {
  const char* name;
  Eigen::Vector3f albedo;   // visible linear RGB in [0, 1]
  float nir_reflectivity;   // near-infrared (905 nm) diffuse reflectivity in [0, 1]
  float retroreflectivity;  // [0, 1]: 1 = return independent of incidence angle
  float specular;           // [0, 1]: mirror reflection of the sky seen by the camera
  float lidar_dropout;      // extra probability that a LiDAR ray hitting it gives no return
  float range_jitter_m;     // extra LiDAR range noise (std. dev.), e.g. porous foliage
};
const MaterialInfo& GetMaterialInfo(MaterialId id);

// What both sensors see at one surface point. The camera uses albedo and specular, the LiDAR
// nir_reflectivity, retroreflectivity, dropout and jitter: they come from independent textures.
struct SurfaceSample {
  MaterialId material = MaterialId::kNone;
  Eigen::Vector3f albedo = Eigen::Vector3f::Zero();
  float nir_reflectivity = 0.0f;
  float retroreflectivity = 0.0f;
  float specular = 0.0f;
  float lidar_dropout = 0.0f;
  float range_jitter_m = 0.0f;
};

// Surface pattern that refines a primitive's material at hit time.
enum class SurfacePattern : std::uint8_t {
  kUniform,   // the primitive's material everywhere
  kPlinth,    // block plinth: kerb sides, sidewalk band on top, grass inside
  kFacade,    // building: windows, frames and a door on the vertical faces, roof on top
  kCarCabin,  // car cabin: paint on top, glass on the sides
  kSign,      // sign plate: retroreflective face on the front side, metal elsewhere
};

// One solid. Boxes are axis-aligned [lo, hi]; cylinders are vertical (centre lo.xy, radius,
// z in [lo.z, hi.z]); spheres have centre lo and radius.
struct Primitive {
  enum class Kind : std::uint8_t { kBox, kCylinder, kSphere };
  Kind kind = Kind::kBox;
  SurfacePattern pattern = SurfacePattern::kUniform;
  MaterialId material = MaterialId::kNone;
  Eigen::Vector3d lo = Eigen::Vector3d::Zero();
  Eigen::Vector3d hi = Eigen::Vector3d::Zero();
  double radius = 0.0;
  Eigen::Vector3f albedo_scale = Eigen::Vector3f::Ones();  // per-object tint of the material
  float nir_scale = 1.0f;                                  // per-object NIR variation
  int detail = -1;  // index into SyntheticScene::facades() / signs() for patterned primitives
};

// Window grid and door of one building (kFacade).
struct FacadeDetail {
  double floor_height_m = 3.0;
  double window_width_m = 1.2, window_height_m = 1.5, window_spacing_m = 3.0;
  double sill_height_m = 0.9;  // window bottom above each floor
  double frame_m = 0.08;       // frame border width
  bool shop_front = false;     // ground floor with large shop windows
  int door_face = 0;           // face with the door: 0 -x, 1 +x, 2 -y, 3 +y
  double door_u_m = 2.0;       // door left edge along its face
};

// Sign plate (kSign): which side carries the face and what is printed on it.
struct SignDetail {
  int front_face = 0;  // 0 -x, 1 +x, 2 -y, 3 +y
  Eigen::Vector3f color = Eigen::Vector3f(0.7f, 0.05f, 0.05f);
  int symbol = 0;  // 0 ring, 1 bar, 2 arrow-like triangle
};

// Result of a ray cast: distance along the (unit) ray, outward normal, primitive (-1 = ground).
struct RayHit {
  double t = 0.0;
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
  int primitive = -1;
};

struct SyntheticSceneOptions {
  double block_size_m = 60.0;  // street grid period
  double road_width_m = 12.0;  // kerb to kerb: two lanes and two parking strips
  double lane_width_m = 3.5;   // each driving lane; the rest is parking
  double sidewalk_width_m = 3.0;
  double kerb_height_m = 0.15;
  double building_height_min_m = 6.0, building_height_max_m = 22.0;
  double building_width_min_m = 8.0, building_width_max_m = 20.0;
  double building_depth_min_m = 9.0, building_depth_max_m = 15.0;
  double building_gap_max_m = 4.0;  // open gaps between neighbouring buildings
  double tree_spacing_m = 12.0;     // along sidewalks; 0 = none
  double streetlight_spacing_m = 25.0;
  double sign_probability = 0.6;         // per block corner
  double parked_car_probability = 0.35;  // per 6.5 m parking slot
  double hedge_probability = 0.3;        // per building front
  double puddle_probability = 0.08;      // per 10 m x 10 m road cell
  double patch_probability = 0.2;        // asphalt repair patch per 8 m x 8 m road cell
  double grid_cell_m = 3.0;              // acceleration grid cell size
  void Check() const;                    // throws std::invalid_argument naming the bad field
};

class SyntheticScene {
 public:
  // Builds the street grid, then blocks, buildings and furniture for every block that overlaps
  // `region` (world xy). Same options, seed and region give the same scene.
  static SyntheticScene Generate(const SyntheticSceneOptions& options, std::uint64_t seed,
                                 const Eigen::AlignedBox2d& region);

  // A scene without generated content (ground plane only); add primitives, then BuildIndex().
  explicit SyntheticScene(const SyntheticSceneOptions& options, std::uint64_t seed = 0);

  int AddPrimitive(const Primitive& primitive);  // returns its index
  int AddFacade(const FacadeDetail& facade);
  int AddSign(const SignDetail& sign);
  void BuildIndex();  // must be called after the last AddPrimitive and before any query

  // Nearest surface along origin + t * dir (dir unit length), t in (t_min, t_max]. The ground
  // plane z = 0 counts. Rays starting inside a solid see its far side.
  bool Intersect(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_min,
                 double t_max, RayHit* hit) const;
  // True when any surface lies along the ray within (t_min, t_max] (shadow rays).
  bool Occluded(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_min,
                double t_max) const;
  // Material and textured appearance at p = origin + hit.t * dir.
  SurfaceSample Shade(const Eigen::Vector3d& p, const RayHit& hit) const;
  // Unsigned distance from p to the nearest surface (ground plane included), searched within
  // max_search_m (returns max_search_m when nothing is closer).
  double DistanceToSurface(const Eigen::Vector3d& p, double max_search_m = 1.0) const;

  const SyntheticSceneOptions& options() const { return options_; }
  const std::vector<Primitive>& primitives() const { return primitives_; }
  double max_height_m() const { return max_height_m_; }

 private:
  MaterialId GroundMaterial(double x, double y) const;
  MaterialId RoadSurface(double x, double y) const;
  MaterialId PatternMaterial(const Primitive& prim, const Eigen::Vector3d& p,
                             const Eigen::Vector3d& n) const;
  void ApplyTexture(const Primitive* prim, const Eigen::Vector3d& p, const Eigen::Vector3d& n,
                    SurfaceSample* sample) const;
  bool ClipToGrid(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double* t0, double* t1) const;
  template <bool kAnyHit>
  bool MarchGrid(const Eigen::Vector3d& o, const Eigen::Vector3d& d, double t_min, double t0,
                 double t1, RayHit* best) const;
  template <bool kAnyHit>
  bool Traverse(const Eigen::Vector3d& origin, const Eigen::Vector3d& dir, double t_min,
                double t_max, RayHit* hit) const;

  SyntheticSceneOptions options_;
  std::uint64_t seed_ = 0;
  std::vector<Primitive> primitives_;
  std::vector<FacadeDetail> facades_;
  std::vector<SignDetail> signs_;
  // Uniform grid over the primitives' xy bounds: cell (i, j) holds cell_items_[cell_begin_[c] ..
  // cell_begin_[c + 1]) with c = j * nx_ + i; cell_top_[c] is the highest z in the cell.
  Eigen::Vector2d grid_origin_ = Eigen::Vector2d::Zero();
  double cell_m_ = 3.0;
  int nx_ = 0, ny_ = 0;
  std::vector<int> cell_begin_, cell_items_;
  std::vector<float> cell_top_;
  double max_height_m_ = 0.0;
  bool indexed_ = false;
};

// Counter-based hashing used for every random draw that must not depend on thread scheduling.
std::uint64_t HashCombine(std::uint64_t a, std::uint64_t b);
double HashUniform(std::uint64_t key);   // [0, 1)
double HashGaussian(std::uint64_t key);  // standard normal

}  // namespace camreloc
