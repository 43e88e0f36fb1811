#include "map/synthetic/synthetic_dataset.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <sstream>
#include <stdexcept>

#include "map/io/frames_io.h"
#include "map/io/json_fields.h"

namespace camreloc {

namespace {

namespace fs = std::filesystem;
using Eigen::Isometry3d;
using Eigen::Matrix3d;
using Eigen::Vector2d;
using Eigen::Vector3d;
using json = nlohmann::json;
using io_internal::JsonFields;

constexpr double kDegToRad = M_PI / 180.0;
constexpr double kFramePeriodS = 0.1;      // 10 Hz
constexpr double kStereoBaselineM = 0.54;  // P1 / P3 only; no right images are rendered

// Random streams of the dataset, each keyed further by frame / query index.
enum Stream : std::uint64_t {
  kLidarStream = 0x11,
  kImageStream = 0x22,
  kQueryStream = 0x33,
  kWobbleStream = 0x44
};

double Elapsed(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - since).count();
}

Matrix3d Rz(double a) { return Eigen::AngleAxisd(a, Vector3d::UnitZ()).toRotationMatrix(); }
Matrix3d Ry(double a) { return Eigen::AngleAxisd(a, Vector3d::UnitY()).toRotationMatrix(); }
Matrix3d Rx(double a) { return Eigen::AngleAxisd(a, Vector3d::UnitX()).toRotationMatrix(); }

// Camera axes (x right, y down, z forward) expressed in a body frame (x forward, y left, z up).
Matrix3d BodyFromCamRotation() {
  Matrix3d r;
  r << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  return r;
}

// ------------------------------------------------------------------ trajectory

// A path piece: a straight line (curvature 0) or a circular arc, starting at p with heading.
struct Piece {
  Vector2d p;
  double heading;
  double length;
  double curvature;  // 1 / radius, positive = left
};

struct PathSample {
  Vector2d p;
  double heading;
};

PathSample SamplePiece(const Piece& piece, double s) {
  const double h = piece.heading;
  if (piece.curvature == 0.0) return {piece.p + s * Vector2d(std::cos(h), std::sin(h)), h};
  const double k = piece.curvature, h1 = h + k * s;
  return {piece.p + Vector2d(std::sin(h1) - std::sin(h), std::cos(h) - std::cos(h1)) / k, h1};
}

// Lane-centre path through the street grid with rounded 90-degree turns.
std::vector<Piece> PlanPath(const TrajectoryOptions& t, double block_m, double needed_m) {
  std::vector<Piece> pieces;
  Vector2d dir(1, 0);
  auto right_of = [](const Vector2d& d) { return Vector2d(d.y(), -d.x()); };
  Vector2d pos = Vector2d(-t.start_before_intersection_m, 0) + t.lane_offset_m * right_of(dir);
  Vector2d intersection(0, 0);
  double length = 0.0;
  auto add_line = [&](const Vector2d& to) {
    const double l = (to - pos).dot(dir);
    if (l < -1e-9) {
      throw std::invalid_argument(
          "trajectory.turn_radius_m too large for start_before_intersection_m / the block size");
    }
    pieces.push_back({pos, std::atan2(dir.y(), dir.x()), std::max(l, 0.0), 0.0});
    pos = to, length += l;
  };
  for (char turn : t.turns) {
    if (turn == 'S') {
      intersection += block_m * dir;
      continue;
    }
    const double side = turn == 'L' ? 1.0 : -1.0;
    const Vector2d next(-side * dir.y(), side * dir.x());
    const Vector2d corner = intersection + t.lane_offset_m * (right_of(dir) + right_of(next));
    add_line(corner - t.turn_radius_m * dir);
    pieces.push_back(
        {pos, std::atan2(dir.y(), dir.x()), 0.5 * M_PI * t.turn_radius_m, side / t.turn_radius_m});
    pos = corner + t.turn_radius_m * next;
    length += 0.5 * M_PI * t.turn_radius_m;
    dir = next;
    intersection += block_m * dir;
  }
  pieces.push_back(
      {pos, std::atan2(dir.y(), dir.x()), std::max(0.0, needed_m - length) + 1.0, 0.0});
  return pieces;
}

std::vector<PathSample> SamplePath(const std::vector<Piece>& pieces, double spacing, int n) {
  std::vector<PathSample> out;
  std::size_t i = 0;
  double piece_start = 0.0;
  for (int k = 0; k < n; ++k) {
    const double s = k * spacing;
    while (i + 1 < pieces.size() && s > piece_start + pieces[i].length) {
      piece_start += pieces[i].length;
      ++i;
    }
    out.push_back(SamplePiece(pieces[i], s - piece_start));
  }
  return out;
}

std::vector<PathSample> Samples(const SyntheticDatasetOptions& o) {
  const TrajectoryOptions& t = o.trajectory;
  const double needed = (t.num_scans - 1) * t.scan_spacing_m;
  return SamplePath(PlanPath(t, o.scene.block_size_m, needed), t.scan_spacing_m, t.num_scans);
}

std::vector<Isometry3d> PlanLidarPoses(const SyntheticDatasetOptions& o) {
  const std::vector<PathSample> samples = Samples(o);
  const double a = o.trajectory.wobble_deg * kDegToRad;
  const double phase1 = 2 * M_PI * HashUniform(HashCombine(o.seed, kWobbleStream));
  const double phase2 = 2 * M_PI * HashUniform(HashCombine(o.seed, kWobbleStream + 1));
  std::vector<Isometry3d> poses;
  for (std::size_t k = 0; k < samples.size(); ++k) {
    const double s = k * o.trajectory.scan_spacing_m;
    Isometry3d T = Isometry3d::Identity();
    T.translation() = Vector3d(samples[k].p.x(), samples[k].p.y(), o.trajectory.lidar_height_m);
    T.linear() = Rz(samples[k].heading) * Ry(a * std::sin(2 * M_PI * s / 17.0 + phase1)) *
                 Rx(a * std::sin(2 * M_PI * s / 23.0 + phase2));
    poses.push_back(T);
  }
  return poses;
}

std::vector<Isometry3d> PlaceQueries(const SyntheticDatasetOptions& o) {
  const std::vector<PathSample> samples = Samples(o);
  std::vector<Isometry3d> poses;
  for (const QueryCameraSpec& q : o.queries) {
    const PathSample& s = samples[q.frame];
    const Vector2d left(-std::sin(s.heading), std::cos(s.heading));
    Isometry3d T = Isometry3d::Identity();
    const Vector2d xy = s.p + q.lateral_offset_m * left;
    T.translation() = Vector3d(xy.x(), xy.y(), q.height_m);
    T.linear() =
        Rz(s.heading + q.yaw_deg * kDegToRad) * Ry(q.pitch_deg * kDegToRad) * BodyFromCamRotation();
    poses.push_back(T);
  }
  return poses;
}

Isometry3d CamFromLidar(const SyntheticDatasetOptions& o) {
  Isometry3d lidar_from_cam = Isometry3d::Identity();
  lidar_from_cam.linear() = Ry(o.cam_pitch_deg * kDegToRad) * BodyFromCamRotation();
  lidar_from_cam.translation() = o.cam_in_lidar_m;
  return lidar_from_cam.inverse();
}

// World xy region the scene must cover: the path and the queries, plus one block around them.
Eigen::AlignedBox2d SceneRegion(const SyntheticDatasetOptions& o,
                                const std::vector<Isometry3d>& lidar,
                                const std::vector<Isometry3d>& queries) {
  Eigen::AlignedBox2d box;
  for (const auto& T : lidar) box.extend(Vector2d(T.translation().head<2>()));
  for (const auto& T : queries) box.extend(Vector2d(T.translation().head<2>()));
  const Vector2d margin = Vector2d::Constant(0.75 * o.scene.block_size_m);
  return {box.min() - margin, box.max() + margin};
}

const SyntheticDatasetOptions& Checked(const SyntheticDatasetOptions& o) {
  o.Check();
  return o;
}

// ------------------------------------------------------------------ JSON config

// Each object of the config is read with JsonFields::Options: absent keys keep their defaults,
// unknown keys are rejected, errors are std::invalid_argument "source: path.key: what".

void ReadScene(const json& j, const std::string& src, SyntheticSceneOptions* s) {
  auto f = JsonFields::Options(j, "scene", src);
  f.Get("block_size_m", &s->block_size_m);
  f.Get("road_width_m", &s->road_width_m);
  f.Get("lane_width_m", &s->lane_width_m);
  f.Get("sidewalk_width_m", &s->sidewalk_width_m);
  f.Get("kerb_height_m", &s->kerb_height_m);
  f.Get("building_height_min_m", &s->building_height_min_m);
  f.Get("building_height_max_m", &s->building_height_max_m);
  f.Get("building_width_min_m", &s->building_width_min_m);
  f.Get("building_width_max_m", &s->building_width_max_m);
  f.Get("building_depth_min_m", &s->building_depth_min_m);
  f.Get("building_depth_max_m", &s->building_depth_max_m);
  f.Get("building_gap_max_m", &s->building_gap_max_m);
  f.Get("tree_spacing_m", &s->tree_spacing_m);
  f.Get("streetlight_spacing_m", &s->streetlight_spacing_m);
  f.Get("sign_probability", &s->sign_probability);
  f.Get("parked_car_probability", &s->parked_car_probability);
  f.Get("hedge_probability", &s->hedge_probability);
  f.Get("puddle_probability", &s->puddle_probability);
  f.Get("patch_probability", &s->patch_probability);
  f.Get("grid_cell_m", &s->grid_cell_m);
  f.Finish();
}

json SceneJson(const SyntheticSceneOptions& s) {
  return {{"block_size_m", s.block_size_m},
          {"road_width_m", s.road_width_m},
          {"lane_width_m", s.lane_width_m},
          {"sidewalk_width_m", s.sidewalk_width_m},
          {"kerb_height_m", s.kerb_height_m},
          {"building_height_min_m", s.building_height_min_m},
          {"building_height_max_m", s.building_height_max_m},
          {"building_width_min_m", s.building_width_min_m},
          {"building_width_max_m", s.building_width_max_m},
          {"building_depth_min_m", s.building_depth_min_m},
          {"building_depth_max_m", s.building_depth_max_m},
          {"building_gap_max_m", s.building_gap_max_m},
          {"tree_spacing_m", s.tree_spacing_m},
          {"streetlight_spacing_m", s.streetlight_spacing_m},
          {"sign_probability", s.sign_probability},
          {"parked_car_probability", s.parked_car_probability},
          {"hedge_probability", s.hedge_probability},
          {"puddle_probability", s.puddle_probability},
          {"patch_probability", s.patch_probability},
          {"grid_cell_m", s.grid_cell_m}};
}

void ReadTrajectory(const json& j, const std::string& src, TrajectoryOptions* t) {
  auto f = JsonFields::Options(j, "trajectory", src);
  f.Get("num_scans", &t->num_scans);
  f.Get("scan_spacing_m", &t->scan_spacing_m);
  f.Get("start_before_intersection_m", &t->start_before_intersection_m);
  f.Get("turns", &t->turns);
  f.Get("turn_radius_m", &t->turn_radius_m);
  f.Get("lane_offset_m", &t->lane_offset_m);
  f.Get("lidar_height_m", &t->lidar_height_m);
  f.Get("wobble_deg", &t->wobble_deg);
  f.Finish();
}

json TrajectoryJson(const TrajectoryOptions& t) {
  return {{"num_scans", t.num_scans},
          {"scan_spacing_m", t.scan_spacing_m},
          {"start_before_intersection_m", t.start_before_intersection_m},
          {"turns", t.turns},
          {"turn_radius_m", t.turn_radius_m},
          {"lane_offset_m", t.lane_offset_m},
          {"lidar_height_m", t.lidar_height_m},
          {"wobble_deg", t.wobble_deg}};
}

void ReadLidar(const json& j, const std::string& src, LidarSimOptions* l) {
  auto f = JsonFields::Options(j, "lidar", src);
  f.Get("num_beams", &l->num_beams);
  f.Get("fov_up_deg", &l->fov_up_deg);
  f.Get("fov_down_deg", &l->fov_down_deg);
  f.Get("horizontal_resolution_deg", &l->horizontal_resolution_deg);
  f.Get("min_range_m", &l->min_range_m);
  f.Get("max_range_m", &l->max_range_m);
  f.Get("range_noise_m", &l->range_noise_m);
  f.Get("dropout_probability", &l->dropout_probability);
  f.Get("incidence_exponent", &l->incidence_exponent);
  f.Get("range_falloff", &l->range_falloff);
  f.Get("intensity_noise", &l->intensity_noise);
  f.Finish();
}

json LidarJson(const LidarSimOptions& l) {
  return {{"num_beams", l.num_beams},
          {"fov_up_deg", l.fov_up_deg},
          {"fov_down_deg", l.fov_down_deg},
          {"horizontal_resolution_deg", l.horizontal_resolution_deg},
          {"min_range_m", l.min_range_m},
          {"max_range_m", l.max_range_m},
          {"range_noise_m", l.range_noise_m},
          {"dropout_probability", l.dropout_probability},
          {"incidence_exponent", l.incidence_exponent},
          {"range_falloff", l.range_falloff},
          {"intensity_noise", l.intensity_noise}};
}

void ReadCamera(const json& j, const std::string& src, SyntheticDatasetOptions* o) {
  auto f = JsonFields::Options(j, "camera", src);
  io_internal::ReadCameraIntrinsics(f, io_internal::CameraKeys::kDefaults, &o->camera);
  CameraSimOptions& p = o->photometry;
  f.Get("sun_azimuth_deg", &p.sun_azimuth_deg);
  f.Get("sun_elevation_deg", &p.sun_elevation_deg);
  f.Get("sun_irradiance", &p.sun_irradiance);
  f.Get("sky_irradiance", &p.sky_irradiance);
  f.Get("shadows", &p.shadows);
  f.Get("exposure", &p.exposure);
  f.Get("gamma", &p.gamma);
  f.Get("read_noise", &p.read_noise);
  f.Get("shot_noise", &p.shot_noise);
  f.Get("vignetting", &p.vignetting);
  f.Get("blur_sigma_px", &p.blur_sigma_px);
  f.Get("color", &p.color);
  std::vector<double> t(o->cam_in_lidar_m.data(), o->cam_in_lidar_m.data() + 3);
  f.Get("cam_in_lidar_m", &t);
  if (t.size() != 3) f.Fail(f.Name("cam_in_lidar_m"), "needs 3 numbers");
  o->cam_in_lidar_m = Vector3d(t[0], t[1], t[2]);
  f.Get("pitch_deg", &o->cam_pitch_deg);
  f.Finish();
}

json CameraOptionsJson(const SyntheticDatasetOptions& o) {
  json j = io_internal::CameraJson(o.camera);
  const CameraSimOptions& p = o.photometry;
  j.update({{"sun_azimuth_deg", p.sun_azimuth_deg},
            {"sun_elevation_deg", p.sun_elevation_deg},
            {"sun_irradiance", p.sun_irradiance},
            {"sky_irradiance", p.sky_irradiance},
            {"shadows", p.shadows},
            {"exposure", p.exposure},
            {"gamma", p.gamma},
            {"read_noise", p.read_noise},
            {"shot_noise", p.shot_noise},
            {"vignetting", p.vignetting},
            {"blur_sigma_px", p.blur_sigma_px},
            {"color", p.color},
            {"cam_in_lidar_m", {o.cam_in_lidar_m.x(), o.cam_in_lidar_m.y(), o.cam_in_lidar_m.z()}},
            {"pitch_deg", o.cam_pitch_deg}});
  return j;
}

QueryCameraSpec ReadQuery(const json& j, const std::string& path, const std::string& src,
                          const Camera& base) {
  auto f = JsonFields::Options(j, path, src);
  QueryCameraSpec q;
  f.Get("name", &q.name);
  f.Get("frame", &q.frame);
  f.Get("lateral_offset_m", &q.lateral_offset_m);
  f.Get("height_m", &q.height_m);
  f.Get("yaw_deg", &q.yaw_deg);
  f.Get("pitch_deg", &q.pitch_deg);
  if (const json* c = f.Sub("camera")) {
    auto fc = JsonFields::Options(*c, path + ".camera", src);
    Camera cam = base;
    io_internal::ReadCameraIntrinsics(fc, io_internal::CameraKeys::kDefaults, &cam);
    fc.Finish();
    q.camera = cam;
  }
  f.Finish();
  return q;
}

json QueryJson(const QueryCameraSpec& q) {
  json j = {
      {"name", q.name},         {"frame", q.frame},     {"lateral_offset_m", q.lateral_offset_m},
      {"height_m", q.height_m}, {"yaw_deg", q.yaw_deg}, {"pitch_deg", q.pitch_deg}};
  if (q.camera) j["camera"] = io_internal::CameraJson(*q.camera);
  return j;
}

// ------------------------------------------------------------------ writers

std::string FrameName(int k) {
  char buf[16];
  std::snprintf(buf, sizeof(buf), "%06d", k);
  return buf;
}

std::size_t WriteBytes(const fs::path& path, const void* data, std::size_t size) {
  std::ofstream out(path, std::ios::binary);
  if (!out) throw std::runtime_error(path.string() + ": cannot open for writing");
  out.write(static_cast<const char*>(data), static_cast<std::streamsize>(size));
  if (!out) throw std::runtime_error(path.string() + ": write failed");
  return size;
}

std::size_t WriteText(const fs::path& path, const std::string& text) {
  return WriteBytes(path, text.data(), text.size());
}

std::size_t WritePng(const fs::path& path, const cv::Mat& image) {
  if (!cv::imwrite(path.string(), image)) {
    throw std::runtime_error(path.string() + ": cannot write PNG");
  }
  return fs::file_size(path);
}

// KITTI .bin: float32 x, y, z, intensity per point.
std::size_t WriteKittiBin(const fs::path& path, const PointCloud& cloud) {
  std::vector<float> data;
  data.reserve(cloud.size() * 4);
  for (std::size_t i = 0; i < cloud.size(); ++i) {
    data.insert(data.end(), {cloud.points[i].x(), cloud.points[i].y(), cloud.points[i].z(),
                             cloud.intensity[i]});
  }
  return WriteBytes(path, data.data(), data.size() * sizeof(float));
}

// One "3x4 row-major" line in KITTI's %e style.
std::string Row34(const Eigen::Matrix<double, 3, 4>& m) {
  std::ostringstream s;
  s << std::scientific << std::setprecision(12);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) s << (r || c ? " " : "") << m(r, c);
  }
  return s.str();
}

std::string CalibText(const Camera& cam, const Isometry3d& cam_from_lidar) {
  Eigen::Matrix<double, 3, 4> P = Eigen::Matrix<double, 3, 4>::Zero();
  P.leftCols<3>() = cam.K();
  Eigen::Matrix<double, 3, 4> P_right = P;
  P_right(0, 3) = -cam.fx * kStereoBaselineM;
  return "P0: " + Row34(P) + "\nP1: " + Row34(P_right) + "\nP2: " + Row34(P) +
         "\nP3: " + Row34(P_right) + "\nTr: " + Row34(cam_from_lidar.matrix().topRows<3>()) + "\n";
}

json MaterialsJson() {
  json list = json::array();
  for (int i = 0; i < kNumMaterials; ++i) {
    const MaterialInfo& m = GetMaterialInfo(static_cast<MaterialId>(i));
    list.push_back({{"id", i},
                    {"name", m.name},
                    {"albedo_rgb", {m.albedo.x(), m.albedo.y(), m.albedo.z()}},
                    {"nir_reflectivity", m.nir_reflectivity},
                    {"retroreflectivity", m.retroreflectivity},
                    {"specular", m.specular},
                    {"lidar_dropout", m.lidar_dropout}});
  }
  return {{"materials", list}};
}

const char* const kOutputFolders[] = {"velodyne",         "velodyne_material", "image_2",
                                      "image_2_material", "image_2_depth",     "queries"};

// Makes out_dir ready: created, or an earlier synth output whose folders are cleared.
void PrepareOutputDir(const fs::path& dir) {
  if (fs::exists(dir)) {
    if (!fs::is_directory(dir)) throw std::runtime_error(dir.string() + ": not a directory");
    if (!fs::is_empty(dir) && !fs::exists(dir / "synth_config.json")) {
      throw std::runtime_error(dir.string() +
                               ": exists, is not empty and is not a synth output (no "
                               "synth_config.json); refusing to overwrite");
    }
    for (const char* sub : kOutputFolders) fs::remove_all(dir / sub);
  }
  fs::create_directories(dir);
}

struct FrameWriter {
  const SyntheticWorld& world;
  fs::path dir;
  SyntheticDatasetSummary* summary;

  void Write(int k) {
    const SyntheticDatasetOptions& o = world.options();
    const std::string name = FrameName(k);
    auto t = std::chrono::steady_clock::now();
    const SimulatedScan scan = world.Scan(k);
    summary->lidar_s += Elapsed(t);
    t = std::chrono::steady_clock::now();
    const SimulatedImage image = world.Image(k);
    summary->camera_s += Elapsed(t);
    t = std::chrono::steady_clock::now();
    std::size_t& bytes = summary->bytes_written;
    bytes += WriteKittiBin(dir / "velodyne" / (name + ".bin"), scan.cloud);
    bytes += WritePng(dir / "image_2" / (name + ".png"), image.image);
    if (o.write_ground_truth) {
      bytes += WriteBytes(dir / "velodyne_material" / (name + ".u8"), scan.material.data(),
                          scan.material.size());
      bytes += WritePng(dir / "image_2_material" / (name + ".png"), image.material);
    }
    if (o.write_depth) {
      cv::Mat depth16;
      image.depth.convertTo(depth16, CV_16U, 256.0);
      bytes += WritePng(dir / "image_2_depth" / (name + ".png"), depth16);
    }
    summary->num_points += scan.cloud.size();
    summary->write_s += Elapsed(t);
  }
};

std::string PosesText(const SyntheticWorld& world) {
  std::string text;
  for (int k = 0; k < world.num_frames(); ++k) {
    text += Row34(world.kitti_pose(k).matrix().topRows<3>()) + "\n";
  }
  return text;
}

std::string TimesText(int n) {
  std::ostringstream s;
  s << std::scientific << std::setprecision(6);
  for (int k = 0; k < n; ++k) s << k * kFramePeriodS << "\n";
  return s.str();
}

json WriteQueries(const SyntheticWorld& world, const fs::path& dir, std::size_t* bytes) {
  const SyntheticDatasetOptions& o = world.options();
  json list = json::array();
  for (int q = 0; q < static_cast<int>(o.queries.size()); ++q) {
    const QueryCameraSpec& spec = o.queries[q];
    const SimulatedImage image = world.QueryImage(q);
    const std::string stem = "queries/" + spec.name;
    *bytes += WritePng(dir / (stem + ".png"), image.image);
    json entry = {{"name", spec.name},
                  {"image", stem + ".png"},
                  {"camera", io_internal::CameraJson(world.query_camera(q))},
                  {"cam_from_map", io_internal::Matrix4RowsJson(world.query_cam_from_map(q))},
                  {"nearest_frame", spec.frame},
                  {"lateral_offset_m", spec.lateral_offset_m},
                  {"height_m", spec.height_m},
                  {"yaw_deg", spec.yaw_deg},
                  {"pitch_deg", spec.pitch_deg}};
    if (o.write_ground_truth) {
      *bytes += WritePng(dir / (stem + "_material.png"), image.material);
      entry["material"] = stem + "_material.png";
    }
    list.push_back(entry);
  }
  return {{"map_frame", "lidar frame of frame 0 (z up; LoadFrames' map frame of this sequence)"},
          {"cam_from_map_layout", "4x4, rows"},
          {"queries", list}};
}

// The queries as a generic frames file (README "Frames file"), so `camreloc eval --map` scores
// them: each query borrows the scan of its nearest frame, with cam_from_lidar chosen so that
// cam_from_lidar * map_from_lidar^-1 is the query's true cam_from_map.
void WriteQueryFrames(const SyntheticWorld& world, const fs::path& dir) {
  std::vector<Frame> frames;
  for (int q = 0; q < static_cast<int>(world.options().queries.size()); ++q) {
    const QueryCameraSpec& spec = world.options().queries[q];
    const int k = std::clamp(spec.frame, 0, world.num_frames() - 1);
    std::ostringstream scan;
    scan << "velodyne/" << std::setw(6) << std::setfill('0') << k << ".bin";
    Frame f;
    f.id = "query/" + spec.name;
    f.image_path = (dir / "queries" / (spec.name + ".png")).string();
    f.scan_path = (dir / scan.str()).string();
    f.scan_options.format = ScanFormat::kKittiBin;
    f.scan_options.intensity_scale = 1.0f;
    f.camera = world.query_camera(q);
    f.map_from_lidar = world.map_from_lidar(k);
    f.cam_from_lidar = world.query_cam_from_map(q) * world.map_from_lidar(k);
    frames.push_back(f);
  }
  WriteFramesJson((dir / "queries_frames.json").string(), frames);
}

}  // namespace

// ------------------------------------------------------------------ options

Camera SyntheticDatasetOptions::DefaultCamera() {
  return Camera::Pinhole(1242, 375, 721.5377, 721.5377, 609.5593, 172.854);
}

void TrajectoryOptions::Check() const {
  auto fail = [](const std::string& field, const std::string& what) {
    throw std::invalid_argument("trajectory." + field + " " + what);
  };
  if (num_scans < 1) fail("num_scans", "must be >= 1");
  if (!(scan_spacing_m > 0.0)) fail("scan_spacing_m", "must be positive");
  if (!(start_before_intersection_m >= 0.0)) fail("start_before_intersection_m", "must be >= 0");
  for (char c : turns) {
    if (c != 'L' && c != 'R' && c != 'S') fail("turns", "may only hold the letters L, R and S");
  }
  if (!(turn_radius_m > 0.0)) fail("turn_radius_m", "must be positive");
  if (!(lidar_height_m > 0.0)) fail("lidar_height_m", "must be positive");
  if (!(wobble_deg >= 0.0 && wobble_deg < 10.0)) fail("wobble_deg", "must be in [0, 10)");
}

void SyntheticDatasetOptions::Check() const {
  scene.Check();
  trajectory.Check();
  if (trajectory.lane_offset_m < 0.0 || trajectory.lane_offset_m > scene.lane_width_m) {
    throw std::invalid_argument("trajectory.lane_offset_m must be in [0, scene.lane_width_m]");
  }
  if (trajectory.turn_radius_m > 0.5 * scene.block_size_m - 2.0 * trajectory.lane_offset_m) {
    throw std::invalid_argument("trajectory.turn_radius_m too large for scene.block_size_m");
  }
  lidar.Check();
  photometry.Check();
  camera.Check();
  if (camera.model != CameraModel::kPinhole) {
    throw std::invalid_argument(
        "camera.model must be pinhole: the KITTI layout stores rectified images (queries may "
        "use radtan)");
  }
  if (!cam_in_lidar_m.allFinite()) throw std::invalid_argument("camera.cam_in_lidar_m not finite");
  if (!(std::abs(cam_pitch_deg) < 60.0))
    throw std::invalid_argument("camera.pitch_deg must be in (-60, 60)");
  if (num_threads < 1) throw std::invalid_argument("num_threads must be >= 1");
  std::set<std::string> names;
  for (std::size_t i = 0; i < queries.size(); ++i) {
    const QueryCameraSpec& q = queries[i];
    const std::string field = "queries[" + std::to_string(i) + "]";
    const bool name_ok = !q.name.empty() && std::all_of(q.name.begin(), q.name.end(), [](char c) {
      return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-';
    });
    if (!name_ok) throw std::invalid_argument(field + ".name must be letters, digits, '_' or '-'");
    if (q.name.size() > 9 && q.name.compare(q.name.size() - 9, 9, "_material") == 0) {
      throw std::invalid_argument(field + ".name may not end in _material");
    }
    if (!names.insert(q.name).second) throw std::invalid_argument(field + ".name is not unique");
    if (q.frame < 0 || q.frame >= trajectory.num_scans) {
      throw std::invalid_argument(field + ".frame must be in [0, trajectory.num_scans)");
    }
    if (!(q.height_m > 0.0)) throw std::invalid_argument(field + ".height_m must be positive");
    if (!(std::abs(q.pitch_deg) < 89.0)) {
      throw std::invalid_argument(field + ".pitch_deg must be in (-89, 89)");
    }
    if (q.camera) {
      q.camera->Check();
      if (q.camera->model == CameraModel::kFisheye) {
        throw std::invalid_argument(field + ".camera.model: fisheye is not rendered");
      }
    }
  }
}

SyntheticDatasetOptions ParseSyntheticDatasetOptions(const std::string& json_text,
                                                     const std::string& source) {
  json j;
  try {
    j = json::parse(json_text);
  } catch (const json::parse_error& e) {
    throw std::invalid_argument(source + ": not valid JSON (" + e.what() + ")");
  }
  SyntheticDatasetOptions o;
  {
    auto f = JsonFields::Options(j, "", source);
    f.Sub("comment");  // free text, ignored
    f.Get("seed", &o.seed);
    f.Get("write_ground_truth", &o.write_ground_truth);
    f.Get("write_depth", &o.write_depth);
    if (const json* s = f.Sub("scene")) ReadScene(*s, source, &o.scene);
    if (const json* t = f.Sub("trajectory")) ReadTrajectory(*t, source, &o.trajectory);
    if (const json* l = f.Sub("lidar")) ReadLidar(*l, source, &o.lidar);
    if (const json* c = f.Sub("camera")) ReadCamera(*c, source, &o);
    if (const json* q = f.Sub("queries")) {
      if (!q->is_array()) f.Fail("queries", "must be an array");
      for (std::size_t i = 0; i < q->size(); ++i) {
        o.queries.push_back(
            ReadQuery((*q)[i], "queries[" + std::to_string(i) + "]", source, o.camera));
      }
    }
    f.Finish();
  }
  try {
    o.Check();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(source + ": " + e.what());
  }
  return o;
}

std::string SyntheticDatasetOptionsToJson(const SyntheticDatasetOptions& o) {
  json queries = json::array();
  for (const QueryCameraSpec& q : o.queries) queries.push_back(QueryJson(q));
  const json j = {{"seed", o.seed},
                  {"write_ground_truth", o.write_ground_truth},
                  {"write_depth", o.write_depth},
                  {"scene", SceneJson(o.scene)},
                  {"trajectory", TrajectoryJson(o.trajectory)},
                  {"lidar", LidarJson(o.lidar)},
                  {"camera", CameraOptionsJson(o)},
                  {"queries", queries}};
  return j.dump(2) + "\n";
}

// ------------------------------------------------------------------ SyntheticWorld

SyntheticWorld::SyntheticWorld(const SyntheticDatasetOptions& options)
    : options_(Checked(options)),
      world_from_lidar_(PlanLidarPoses(options_)),
      world_from_query_cam_(PlaceQueries(options_)),
      cam_from_lidar_(CamFromLidar(options_)),
      world_from_map_(world_from_lidar_.front()),
      scene_(SyntheticScene::Generate(
          options_.scene, options_.seed,
          SceneRegion(options_, world_from_lidar_, world_from_query_cam_))) {}

double SyntheticWorld::path_length_m() const {
  return (num_frames() - 1) * options_.trajectory.scan_spacing_m;
}

Isometry3d SyntheticWorld::map_from_lidar(int frame) const {
  return world_from_map_.inverse() * world_from_lidar_.at(frame);
}

Isometry3d SyntheticWorld::map_from_cam(int frame) const {
  return map_from_lidar(frame) * cam_from_lidar_.inverse();
}

Isometry3d SyntheticWorld::kitti_pose(int frame) const {
  return cam_from_lidar_ * map_from_lidar(frame) * cam_from_lidar_.inverse();
}

Isometry3d SyntheticWorld::query_cam_from_map(int query) const {
  return world_from_query_cam_.at(query).inverse() * world_from_map_;
}

const Camera& SyntheticWorld::query_camera(int query) const {
  const QueryCameraSpec& q = options_.queries.at(query);
  return q.camera ? *q.camera : options_.camera;
}

SimulatedScan SyntheticWorld::Scan(int frame) const {
  return SimulateLidarScan(options_.lidar, scene_, world_from_lidar_.at(frame),
                           HashCombine(HashCombine(options_.seed, kLidarStream), frame),
                           options_.num_threads);
}

SimulatedImage SyntheticWorld::Image(int frame) const {
  return RenderCameraImage(options_.photometry, options_.camera, scene_,
                           world_from_lidar_.at(frame) * cam_from_lidar_.inverse(),
                           HashCombine(HashCombine(options_.seed, kImageStream), frame),
                           options_.num_threads);
}

SimulatedImage SyntheticWorld::QueryImage(int query) const {
  return RenderCameraImage(
      options_.photometry, query_camera(query), scene_, world_from_query_cam_.at(query),
      HashCombine(HashCombine(options_.seed, kQueryStream), query), options_.num_threads);
}

SyntheticDatasetSummary WriteSyntheticDataset(const SyntheticDatasetOptions& options,
                                              const std::string& out_dir,
                                              const SyntheticProgress& progress) {
  const auto start = std::chrono::steady_clock::now();
  SyntheticDatasetSummary summary;
  summary.out_dir = out_dir;
  const SyntheticWorld world(options);
  summary.scene_s = Elapsed(start);
  summary.num_frames = world.num_frames();
  summary.num_queries = static_cast<int>(options.queries.size());
  summary.num_primitives = world.scene().primitives().size();
  summary.path_length_m = world.path_length_m();

  const fs::path dir(out_dir);
  PrepareOutputDir(dir);
  for (const char* sub : {"velodyne", "image_2"}) fs::create_directories(dir / sub);
  if (options.write_ground_truth) {
    fs::create_directories(dir / "velodyne_material");
    fs::create_directories(dir / "image_2_material");
  }
  if (options.write_depth) fs::create_directories(dir / "image_2_depth");
  if (!options.queries.empty()) fs::create_directories(dir / "queries");

  std::size_t& bytes = summary.bytes_written;
  bytes += WriteText(dir / "synth_config.json", SyntheticDatasetOptionsToJson(options));
  bytes += WriteText(dir / "calib.txt", CalibText(options.camera, world.cam_from_lidar()));
  bytes += WriteText(dir / "poses.txt", PosesText(world));
  bytes += WriteText(dir / "times.txt", TimesText(world.num_frames()));
  bytes += WriteText(dir / "materials.json", MaterialsJson().dump(2) + "\n");

  const std::size_t total = world.num_frames() + options.queries.size();
  FrameWriter writer{world, dir, &summary};
  for (int k = 0; k < world.num_frames(); ++k) {
    writer.Write(k);
    if (progress) progress(k + 1, total);
  }
  const auto tq = std::chrono::steady_clock::now();
  bytes += WriteText(dir / "queries.json", WriteQueries(world, dir, &bytes).dump(2) + "\n");
  if (!options.queries.empty()) WriteQueryFrames(world, dir);
  summary.camera_s += Elapsed(tq);
  if (progress) progress(total, total);
  summary.total_s = Elapsed(start);
  return summary;
}

}  // namespace camreloc
