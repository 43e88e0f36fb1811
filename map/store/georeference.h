// WGS84 <-> map frame through the map's projector info (Autoware map_projector_info.yaml).
// GeographicLib stays inside georeference.cc.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <string>

namespace camreloc {

enum class ProjectorType {
  kLocal,              // no georeference: WGS84 conversions throw
  kLocalCartesian,     // ENU tangent plane at map_origin (x east, y north, z up), metres
  kLocalCartesianUTM,  // UTM easting/northing/alt minus those of map_origin (Autoware)
};

struct ProjectorInfo {
  ProjectorType type = ProjectorType::kLocal;
  double origin_latitude_deg = 0.0;
  double origin_longitude_deg = 0.0;
  double origin_altitude_m = 0.0;  // ellipsoidal (WGS84)
  void Check() const;              // throws std::invalid_argument naming the bad field
};

// Reads / writes map_projector_info.yaml (projector_type, vertical_datum, map_origin{latitude,
// longitude, altitude}). Writing is atomic. Throws std::runtime_error naming file and field.
ProjectorInfo ReadProjectorInfo(const std::string& path);
void WriteProjectorInfo(const std::string& path, const ProjectorInfo& info);

// A camera pose in WGS84 terms: its centre and the compass heading of its optical axis projected
// on the map's ground plane (deg clockwise from north, in [0, 360)).
struct Wgs84Pose {
  Eigen::Vector3d lat_lon_alt = Eigen::Vector3d::Zero();  // deg, deg, m (ellipsoidal)
  double heading_deg = 0.0;
};

class Georeference {
 public:
  explicit Georeference(const ProjectorInfo& info);
  const ProjectorInfo& info() const { return info_; }
  bool georeferenced() const { return info_.type != ProjectorType::kLocal; }
  // (latitude deg, longitude deg, altitude m) -> map frame (m). Throws for kLocal.
  Eigen::Vector3d MapFromWgs84(const Eigen::Vector3d& lat_lon_alt) const;
  Eigen::Vector3d Wgs84FromMap(const Eigen::Vector3d& p_in_map) const;
  // Heading (deg, clockwise from north, as compasses give it) -> yaw of the map x axis convention
  // (rad, counter-clockwise from map +x). Grid convergence of UTM is taken into account.
  double MapYawFromHeading(double heading_deg, const Eigen::Vector3d& lat_lon_alt) const;
  // The inverse: map yaw (rad, counter-clockwise from map +x) at a WGS84 position -> compass
  // heading (deg clockwise from north, in [0, 360)).
  double HeadingFromMapYaw(double yaw_rad, const Eigen::Vector3d& lat_lon_alt) const;
  // cam_from_map of a level camera (x right, y down, z forward; map z up) at a WGS84 position,
  // looking along a compass heading (deg clockwise from north). Throws for kLocal.
  Eigen::Isometry3d LevelCamFromMap(const Eigen::Vector3d& lat_lon_alt, double heading_deg) const;
  // The WGS84 position and heading of a camera at cam_from_map (the heading of its yaw, see
  // map/camera_pose_ypr.h). Throws for kLocal. LevelCamFromMap inverts it for a level camera.
  Wgs84Pose CameraWgs84Pose(const Eigen::Isometry3d& cam_from_map) const;

 private:
  // LocalCartesian: rotation from the ENU frame at lat_lon_alt to the map (origin ENU) frame.
  Eigen::Matrix3d MapFromLocalEnu(const Eigen::Vector3d& lat_lon_alt) const;
  // LocalCartesianUTM: bearing of grid north clockwise from true north at lat_lon_alt (deg).
  double GridConvergenceDeg(const Eigen::Vector3d& lat_lon_alt) const;

  ProjectorInfo info_;
  int utm_zone_ = 0;
  bool utm_north_ = true;
  double origin_easting_ = 0.0, origin_northing_ = 0.0;
};

}  // namespace camreloc
