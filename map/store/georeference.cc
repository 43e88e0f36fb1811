#include "map/store/georeference.h"

#include <unistd.h>
#include <yaml-cpp/yaml.h>

#include <GeographicLib/LocalCartesian.hpp>
#include <GeographicLib/UTMUPS.hpp>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <stdexcept>
#include <vector>

#include "map/camera_pose_ypr.h"
#include "map/io/atomic_file.h"

namespace camreloc {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDegToRad = kPi / 180.0;
constexpr double kUtmFalseNorthingSouth_m = 10e6;  // southern-hemisphere false northing

std::string ProjectorTypeName(ProjectorType type) {
  switch (type) {
    case ProjectorType::kLocal:
      return "Local";
    case ProjectorType::kLocalCartesian:
      return "LocalCartesian";
    case ProjectorType::kLocalCartesianUTM:
      return "LocalCartesianUTM";
  }
  return "Local";
}

ProjectorType ProjectorTypeFromName(const std::string& name, const std::string& path) {
  if (name == "Local") return ProjectorType::kLocal;
  if (name == "LocalCartesian") return ProjectorType::kLocalCartesian;
  if (name == "LocalCartesianUTM") return ProjectorType::kLocalCartesianUTM;
  throw std::runtime_error(path + ": projector_type: unknown value '" + name +
                           "' (supported: Local, LocalCartesian, LocalCartesianUTM)");
}

// Reads map_origin.<field> as a double; throws naming file and field.
double ReadOriginField(const YAML::Node& origin, const std::string& field,
                       const std::string& path) {
  const YAML::Node node = origin[field];
  if (!node) throw std::runtime_error(path + ": missing map_origin." + field);
  try {
    return node.as<double>();
  } catch (const YAML::Exception&) {
    throw std::runtime_error(path + ": map_origin." + field + " is not a number");
  }
}

std::string ReadScalar(const YAML::Node& node, const std::string& field, const std::string& path) {
  try {
    return node.as<std::string>();
  } catch (const YAML::Exception&) {
    throw std::runtime_error(path + ": " + field + " is not a scalar");
  }
}

ProjectorInfo ParseProjectorInfo(const YAML::Node& root, const std::string& path) {
  if (!root.IsMap()) throw std::runtime_error(path + ": expected a YAML mapping at top level");
  if (!root["projector_type"]) throw std::runtime_error(path + ": missing projector_type");
  ProjectorInfo info;
  info.type =
      ProjectorTypeFromName(ReadScalar(root["projector_type"], "projector_type", path), path);
  if (root["vertical_datum"]) {
    const std::string datum = ReadScalar(root["vertical_datum"], "vertical_datum", path);
    if (datum != "WGS84") {
      throw std::runtime_error(path + ": vertical_datum: unsupported value '" + datum +
                               "' (supported: WGS84)");
    }
  }
  if (info.type == ProjectorType::kLocal) return info;
  const YAML::Node origin = root["map_origin"];
  if (!origin || !origin.IsMap()) throw std::runtime_error(path + ": missing map_origin");
  info.origin_latitude_deg = ReadOriginField(origin, "latitude", path);
  info.origin_longitude_deg = ReadOriginField(origin, "longitude", path);
  info.origin_altitude_m = ReadOriginField(origin, "altitude", path);
  try {
    info.Check();
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(path + ": " + e.what());
  }
  return info;
}

std::string FormatProjectorInfo(const ProjectorInfo& info) {
  std::ostringstream out;
  out << std::setprecision(17);
  out << "projector_type: " << ProjectorTypeName(info.type) << "\n";
  if (info.type == ProjectorType::kLocal) return out.str();
  out << "vertical_datum: WGS84\n"
      << "map_origin:\n"
      << "  latitude: " << info.origin_latitude_deg << "\n"
      << "  longitude: " << info.origin_longitude_deg << "\n"
      << "  altitude: " << info.origin_altitude_m << "\n";
  return out.str();
}

double WrapAngleRad(double a) { return std::atan2(std::sin(a), std::cos(a)); }

}  // namespace

void ProjectorInfo::Check() const {
  if (type == ProjectorType::kLocal) return;
  if (!std::isfinite(origin_latitude_deg) || std::abs(origin_latitude_deg) > 90.0) {
    throw std::invalid_argument("map_origin.latitude out of range [-90, 90]");
  }
  if (!std::isfinite(origin_longitude_deg) || std::abs(origin_longitude_deg) > 180.0) {
    throw std::invalid_argument("map_origin.longitude out of range [-180, 180]");
  }
  if (!std::isfinite(origin_altitude_m)) {
    throw std::invalid_argument("map_origin.altitude must be finite");
  }
  if (type == ProjectorType::kLocalCartesianUTM &&
      (origin_latitude_deg < -80.0 || origin_latitude_deg > 84.0)) {
    throw std::invalid_argument("map_origin.latitude outside the UTM range [-80, 84]");
  }
}

ProjectorInfo ReadProjectorInfo(const std::string& path) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::BadFile&) {
    throw std::runtime_error(path + ": cannot open projector info");
  } catch (const YAML::Exception& e) {
    throw std::runtime_error(path + ": malformed YAML: " + e.what());
  }
  return ParseProjectorInfo(root, path);
}

void WriteProjectorInfo(const std::string& path, const ProjectorInfo& info) {
  info.Check();
  WriteFileAtomic(path, FormatProjectorInfo(info));
}

Georeference::Georeference(const ProjectorInfo& info) : info_(info) {
  info_.Check();
  if (info_.type != ProjectorType::kLocalCartesianUTM) return;
  double gamma = 0.0, k = 0.0;
  GeographicLib::UTMUPS::Forward(info_.origin_latitude_deg, info_.origin_longitude_deg, utm_zone_,
                                 utm_north_, origin_easting_, origin_northing_, gamma, k);
}

Eigen::Vector3d Georeference::MapFromWgs84(const Eigen::Vector3d& lla) const {
  if (!georeferenced()) throw std::logic_error("Georeference: map projector is Local");
  if (info_.type == ProjectorType::kLocalCartesian) {
    const GeographicLib::LocalCartesian enu(info_.origin_latitude_deg, info_.origin_longitude_deg,
                                            info_.origin_altitude_m);
    Eigen::Vector3d p;
    enu.Forward(lla.x(), lla.y(), lla.z(), p.x(), p.y(), p.z());
    return p;
  }
  // UTM in the origin's zone (forced), northing continued across the equator.
  int zone = 0;
  bool north = true;
  double easting = 0.0, northing = 0.0, gamma = 0.0, k = 0.0;
  GeographicLib::UTMUPS::Forward(lla.x(), lla.y(), zone, north, easting, northing, gamma, k,
                                 utm_zone_);
  if (north != utm_north_) northing += north ? kUtmFalseNorthingSouth_m : -kUtmFalseNorthingSouth_m;
  return {easting - origin_easting_, northing - origin_northing_,
          lla.z() - info_.origin_altitude_m};
}

Eigen::Vector3d Georeference::Wgs84FromMap(const Eigen::Vector3d& p_in_map) const {
  if (!georeferenced()) throw std::logic_error("Georeference: map projector is Local");
  Eigen::Vector3d lla;
  if (info_.type == ProjectorType::kLocalCartesian) {
    const GeographicLib::LocalCartesian enu(info_.origin_latitude_deg, info_.origin_longitude_deg,
                                            info_.origin_altitude_m);
    enu.Reverse(p_in_map.x(), p_in_map.y(), p_in_map.z(), lla.x(), lla.y(), lla.z());
    return lla;
  }
  const double easting = p_in_map.x() + origin_easting_;
  double northing = p_in_map.y() + origin_northing_;
  bool north = utm_north_;
  if (utm_north_ && northing < 0.0) {
    north = false;
    northing += kUtmFalseNorthingSouth_m;
  } else if (!utm_north_ && northing >= kUtmFalseNorthingSouth_m) {
    north = true;
    northing -= kUtmFalseNorthingSouth_m;
  }
  GeographicLib::UTMUPS::Reverse(utm_zone_, north, easting, northing, lla.x(), lla.y());
  lla.z() = p_in_map.z() + info_.origin_altitude_m;
  return lla;
}

Eigen::Isometry3d Georeference::LevelCamFromMap(const Eigen::Vector3d& lat_lon_alt,
                                                double heading_deg) const {
  const double yaw = MapYawFromHeading(heading_deg, lat_lon_alt);
  const Eigen::Vector3d forward(std::cos(yaw), std::sin(yaw), 0.0), up = Eigen::Vector3d::UnitZ();
  Eigen::Isometry3d map_from_cam = Eigen::Isometry3d::Identity();
  map_from_cam.linear().col(2) = forward;               // z forward
  map_from_cam.linear().col(1) = -up;                   // y down
  map_from_cam.linear().col(0) = (-up).cross(forward);  // x right
  map_from_cam.translation() = MapFromWgs84(lat_lon_alt);
  return map_from_cam.inverse();
}

double Georeference::MapYawFromHeading(double heading_deg, const Eigen::Vector3d& lla) const {
  if (!georeferenced()) throw std::logic_error("Georeference: map projector is Local");
  const double heading_rad = heading_deg * kDegToRad;
  if (info_.type == ProjectorType::kLocalCartesian) {
    // Heading direction in the point's own ENU frame, rotated into the map (origin ENU) frame.
    const Eigen::Vector3d dir =
        MapFromLocalEnu(lla) * Eigen::Vector3d(std::sin(heading_rad), std::cos(heading_rad), 0.0);
    return std::atan2(dir.y(), dir.x());
  }
  const double grid_azimuth_rad = (heading_deg - GridConvergenceDeg(lla)) * kDegToRad;
  return WrapAngleRad(kPi / 2.0 - grid_azimuth_rad);
}

Wgs84Pose Georeference::CameraWgs84Pose(const Eigen::Isometry3d& cam_from_map) const {
  const CameraPoseYpr ypr = CameraPoseYprFromCamFromMap(cam_from_map);
  Wgs84Pose pose;
  pose.lat_lon_alt = Wgs84FromMap(ypr.position_in_map);
  pose.heading_deg = HeadingFromMapYaw(ypr.yaw_deg * kDegToRad, pose.lat_lon_alt);
  return pose;
}

double Georeference::HeadingFromMapYaw(double yaw_rad, const Eigen::Vector3d& lla) const {
  if (!georeferenced()) throw std::logic_error("Georeference: map projector is Local");
  double heading_deg;
  if (info_.type == ProjectorType::kLocalCartesian) {
    // MapYawFromHeading projects the local horizontal heading direction d onto the map's ground
    // plane; invert exactly: d is the local horizontal direction whose map image lies in the
    // vertical map plane of `yaw`, i.e. is orthogonal to that plane's normal n.
    const Eigen::Matrix3d map_from_local = MapFromLocalEnu(lla);
    const Eigen::Vector3d dir(std::cos(yaw_rad), std::sin(yaw_rad), 0.0);
    const Eigen::Vector3d n_in_local =
        map_from_local.transpose() * Eigen::Vector3d::UnitZ().cross(dir);
    Eigen::Vector3d d(n_in_local.y(), -n_in_local.x(), 0.0);
    if ((map_from_local * d).dot(dir) < 0.0) d = -d;
    heading_deg = std::atan2(d.x(), d.y()) / kDegToRad;
  } else {
    heading_deg = (kPi / 2.0 - yaw_rad) / kDegToRad + GridConvergenceDeg(lla);
  }
  heading_deg = std::fmod(heading_deg, 360.0);
  return heading_deg < 0.0 ? heading_deg + 360.0 : heading_deg;
}

Eigen::Matrix3d Georeference::MapFromLocalEnu(const Eigen::Vector3d& lla) const {
  const GeographicLib::LocalCartesian enu(info_.origin_latitude_deg, info_.origin_longitude_deg,
                                          info_.origin_altitude_m);
  double x, y, z;
  std::vector<double> m(9);
  enu.Forward(lla.x(), lla.y(), lla.z(), x, y, z, m);
  return Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(m.data());
}

// gamma: meridian convergence, the bearing of grid north clockwise from true north.
double Georeference::GridConvergenceDeg(const Eigen::Vector3d& lla) const {
  int zone = 0;
  bool north = true;
  double easting, northing, gamma = 0.0, k;
  GeographicLib::UTMUPS::Forward(lla.x(), lla.y(), zone, north, easting, northing, gamma, k,
                                 utm_zone_);
  return gamma;
}

}  // namespace camreloc
