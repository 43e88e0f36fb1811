#include "localize/calib/calibration_io.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "map/io/atomic_file.h"

namespace camreloc {
namespace {

using nlohmann::json;

[[noreturn]] void Fail(const std::string& path, const std::string& message) {
  throw std::runtime_error(path + ": " + message);
}

std::string ReadText(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) Fail(path, "cannot open");
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A rigid 4x4 from JSON rows [[4], [4], [4], [4]] (or 16 numbers), checked.
Eigen::Isometry3d RigidFromJson(const json& j, const std::string& path, const std::string& field) {
  std::vector<double> v;
  if (!j.is_array()) Fail(path, field + ": expected a 4x4 array");
  for (const json& row : j) {
    if (row.is_array()) {
      if (row.size() != 4) Fail(path, field + ": every row needs 4 numbers");
      for (const json& x : row) {
        if (!x.is_number()) Fail(path, field + ": not a number");
        v.push_back(x.get<double>());
      }
    } else if (row.is_number()) {
      v.push_back(row.get<double>());
    } else {
      Fail(path, field + ": not a number");
    }
  }
  if (v.size() != 16) Fail(path, field + ": expected 16 numbers, got " + std::to_string(v.size()));
  Eigen::Matrix4d m;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) m(r, c) = v[4 * r + c];
  if (!m.allFinite()) Fail(path, field + ": non-finite value");
  const Eigen::Matrix3d R = m.topLeftCorner<3, 3>();
  if ((R * R.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-3 ||
      std::abs(R.determinant() - 1.0) > 1e-3)
    Fail(path, field + ": the rotation part is not a rotation");
  if ((m.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-9)
    Fail(path, field + ": the last row is not 0 0 0 1");
  Eigen::Isometry3d t = Eigen::Isometry3d::Identity();
  t.linear() = Eigen::Quaterniond(R).normalized().toRotationMatrix();
  t.translation() = m.topRightCorner<3, 1>();
  return t;
}

json Rows(const Eigen::Isometry3d& t) {
  json rows = json::array();
  for (int r = 0; r < 4; ++r) {
    json row = json::array();
    for (int c = 0; c < 4; ++c) row.push_back(t.matrix()(r, c));
    rows.push_back(row);
  }
  return rows;
}

std::string Numbers(const Eigen::MatrixXd& m) {  // row-major, full precision
  std::string s;
  char buf[40];
  for (int r = 0; r < m.rows(); ++r)
    for (int c = 0; c < m.cols(); ++c) {
      std::snprintf(buf, sizeof(buf), "%.12e", m(r, c));
      s += (s.empty() ? "" : " ") + std::string(buf);
    }
  return s;
}

ExtrinsicGuess FromKittiText(const std::string& path) {
  const KittiObjectCalib calib = ReadKittiObjectCalib(path);
  Eigen::Isometry3d cam_from_rect0;
  CameraFromProjection(calib.P[2], &cam_from_rect0);
  ExtrinsicGuess g;
  g.common = cam_from_rect0 * calib.rect0_from_velo;
  return g;
}

ExtrinsicGuess FromJson(const json& j, const std::string& path) {
  ExtrinsicGuess g;
  if (!j.is_object()) Fail(path, "expected a JSON object");
  if (j.contains("cam_from_lidar")) {
    g.common = RigidFromJson(j["cam_from_lidar"], path, "cam_from_lidar");
    return g;
  }
  if (j.contains("frames")) {
    for (const Frame& f : ReadFramesJson(path)) g.per_frame[f.id] = f.cam_from_lidar;
    return g;
  }
  if (j.size() == 1 && j.begin().value().is_object()) {  // OpenCalib: one top-level key
    const std::string key = j.begin().key();
    const json& o = j.begin().value();
    if (!o.contains("param") || !o["param"].contains("sensor_calib") ||
        !o["param"]["sensor_calib"].contains("data"))
      Fail(path, key + ".param.sensor_calib.data: missing");
    g.common =
        RigidFromJson(o["param"]["sensor_calib"]["data"], path, key + ".param.sensor_calib.data");
    return g;
  }
  Fail(path,
       "no extrinsic found (expected cam_from_lidar, frames, or an OpenCalib "
       "<lidar>-to-<camera>-extrinsic object)");
}

}  // namespace

Eigen::Isometry3d ExtrinsicGuess::For(const std::string& id, const std::string& source) const {
  const auto it = per_frame.find(id);
  if (it != per_frame.end()) return it->second;
  if (common) return *common;
  throw std::runtime_error(source + ": no extrinsic for frame '" + id + "'");
}

ExtrinsicGuess ReadExtrinsicGuess(const std::string& path) {
  const std::string text = ReadText(path);
  const std::size_t first = text.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) Fail(path, "empty file");
  if (text[first] == '{') {
    json j;
    try {
      j = json::parse(text);
    } catch (const json::parse_error& e) {
      Fail(path, std::string("not valid JSON: ") + e.what());
    }
    return FromJson(j, path);
  }
  if (text.find("Tr_velo_to_cam") == std::string::npos &&
      text.find("Tr_velo_cam") == std::string::npos)
    Fail(path, "Tr_velo_to_cam: missing (neither a KITTI calib nor JSON)");
  return FromKittiText(path);
}

json ExtrinsicJson(const Eigen::Isometry3d& cam_from_lidar) {
  const Eigen::Quaterniond q(cam_from_lidar.linear());
  const Eigen::Vector3d t = cam_from_lidar.translation();
  return {{"cam_from_lidar", Rows(cam_from_lidar)},
          {"quaternion_wxyz", {q.w(), q.x(), q.y(), q.z()}},
          {"translation_m", {t.x(), t.y(), t.z()}}};
}

void WriteKittiCalib(const std::string& path, const Camera& camera,
                     const Eigen::Isometry3d& cam_from_lidar) {
  if (camera.model != CameraModel::kPinhole)
    Fail(path, "a KITTI calib holds a pinhole camera; this one is " + ToString(camera.model));
  Eigen::Matrix<double, 3, 4> P = Eigen::Matrix<double, 3, 4>::Zero();
  P.leftCols<3>() = camera.K();
  std::string text;
  for (int i = 0; i < 4; ++i) text += "P" + std::to_string(i) + ": " + Numbers(P) + "\n";
  text += "R0_rect: " + Numbers(Eigen::Matrix3d::Identity()) + "\n";
  text += "Tr_velo_to_cam: " + Numbers(cam_from_lidar.matrix().topRows<3>()) + "\n";
  text += "Tr_imu_to_velo: " + Numbers(Eigen::Matrix<double, 3, 4>::Identity()) + "\n";
  WriteFileAtomic(path, text);
}

void WriteOpenCalibExtrinsic(const std::string& path, const Eigen::Isometry3d& cam_from_lidar,
                             const std::string& lidar_name, const std::string& camera_name) {
  const json j = {{lidar_name + "-to-" + camera_name + "-extrinsic",
                   {{"sensor_name", lidar_name},
                    {"target_sensor_name", camera_name},
                    {"device_type", "relational"},
                    {"param_type", "extrinsic"},
                    {"param",
                     {{"time_lag", 0},
                      {"sensor_calib",
                       {{"rows", 4},
                        {"cols", 4},
                        {"type", 6},
                        {"continuous", true},
                        {"data", Rows(cam_from_lidar)}}}}}}}};
  WriteFileAtomic(path, j.dump(4) + "\n");
}

void WriteExtrinsicJson(const std::string& path, const Eigen::Isometry3d& cam_from_lidar) {
  WriteFileAtomic(path, ExtrinsicJson(cam_from_lidar).dump(2) + "\n");
}

}  // namespace camreloc
