#include "map/store/georeference.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "test_support.h"

namespace camreloc {
namespace {

constexpr double kPi = 3.14159265358979323846;

ProjectorInfo Origin(ProjectorType type, double lat, double lon, double alt) {
  ProjectorInfo info;
  info.type = type;
  info.origin_latitude_deg = lat;
  info.origin_longitude_deg = lon;
  info.origin_altitude_m = alt;
  return info;
}

std::string TempPath(const std::string& name) { return test::TempPath("georeference", name); }

using test::WriteText;

struct Place {
  const char* name;
  double lat, lon, alt;
};

// Tokyo, Sydney (southern hemisphere), next to the 6 deg E UTM zone edge, just north of the
// equator (map points reach the southern hemisphere), Tromso (high latitude).
const Place kPlaces[] = {{"tokyo", 35.6812, 139.7671, 40.0},
                         {"sydney", -33.8688, 151.2093, 58.0},
                         {"zone_edge", 48.2, 5.995, 300.0},
                         {"equator", 0.004, 30.0, 1200.0},
                         {"tromso", 69.6492, 18.9553, 10.0}};

class RoundTrip : public ::testing::TestWithParam<ProjectorType> {};

TEST_P(RoundTrip, MapToWgs84ToMapBelowOneMillimetre) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> xy(-5000.0, 5000.0), z(-100.0, 100.0);
  for (const Place& place : kPlaces) {
    const Georeference geo(Origin(GetParam(), place.lat, place.lon, place.alt));
    for (int i = 0; i < 200; ++i) {
      const Eigen::Vector3d p(xy(rng), xy(rng), z(rng));
      const Eigen::Vector3d back = geo.MapFromWgs84(geo.Wgs84FromMap(p));
      ASSERT_LT((back - p).norm(), 1e-3) << place.name << " " << p.transpose();
    }
    EXPECT_LT(geo.MapFromWgs84({place.lat, place.lon, place.alt}).norm(), 1e-6) << place.name;
  }
}

TEST_P(RoundTrip, Wgs84ToMapToWgs84) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> d(-0.03, 0.03);
  for (const Place& place : kPlaces) {
    const Georeference geo(Origin(GetParam(), place.lat, place.lon, place.alt));
    for (int i = 0; i < 100; ++i) {
      const Eigen::Vector3d lla(place.lat + d(rng), place.lon + d(rng), place.alt + 1000 * d(rng));
      const Eigen::Vector3d back = geo.Wgs84FromMap(geo.MapFromWgs84(lla));
      EXPECT_NEAR(back.x(), lla.x(), 1e-8) << place.name;
      EXPECT_NEAR(back.y(), lla.y(), 1e-8) << place.name;
      EXPECT_NEAR(back.z(), lla.z(), 1e-3) << place.name;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Projectors, RoundTrip,
                         ::testing::Values(ProjectorType::kLocalCartesian,
                                           ProjectorType::kLocalCartesianUTM));

TEST(Georeference, ThousandMetresNorthLiteral) {
  // Meridional radius of curvature at the equator M0 = a (1 - e^2) = 6335439.327 m (WGS84):
  // 1000 m north is 1000 / M0 rad; on the UTM central meridian the scale is k0 = 0.9996.
  const Georeference enu(Origin(ProjectorType::kLocalCartesian, 0.0, 3.0, 0.0));
  const Eigen::Vector3d a = enu.Wgs84FromMap({0.0, 1000.0, 0.0});
  EXPECT_NEAR(a.x(), 0.0090436948, 1e-6);
  EXPECT_NEAR(a.y(), 3.0, 1e-9);
  const Georeference utm(Origin(ProjectorType::kLocalCartesianUTM, 0.0, 3.0, 0.0));
  const Eigen::Vector3d b = utm.Wgs84FromMap({0.0, 1000.0, 5.0});
  EXPECT_NEAR(b.x(), 0.0090473137, 1e-6);
  EXPECT_NEAR(b.y(), 3.0, 1e-9);
  EXPECT_NEAR(b.z(), 5.0, 1e-9);
}

TEST(Georeference, UtmEastingIsMetresAlongTheEquator) {
  // Along the equator UTM x = k0 * a * dlon (a = 6378137 m).
  const Georeference utm(Origin(ProjectorType::kLocalCartesianUTM, 0.0, 3.0, 100.0));
  const Eigen::Vector3d p = utm.MapFromWgs84({0.0, 3.01, 150.0});
  EXPECT_NEAR(p.x(), 0.9996 * 6378137.0 * 0.01 * kPi / 180.0, 1e-2);
  EXPECT_NEAR(p.y(), 0.0, 1e-6);
  EXPECT_NEAR(p.z(), 50.0, 1e-9);
}

// The map direction of a small geodesic step north / east equals the yaw for heading 0 / 90.
TEST_P(RoundTrip, MapYawFromHeadingMatchesFiniteDifferences) {
  for (const Place& place : kPlaces) {
    const Georeference geo(Origin(GetParam(), place.lat, place.lon, place.alt));
    const Eigen::Vector3d lla(place.lat + 0.02, place.lon + 0.03, place.alt);
    const Eigen::Vector3d p = geo.MapFromWgs84(lla);
    const Eigen::Vector3d north = geo.MapFromWgs84(lla + Eigen::Vector3d(1e-6, 0, 0)) - p;
    const Eigen::Vector3d east = geo.MapFromWgs84(lla + Eigen::Vector3d(0, 1e-6, 0)) - p;
    const double yaw_n = geo.MapYawFromHeading(0.0, lla);
    const double yaw_e = geo.MapYawFromHeading(90.0, lla);
    EXPECT_NEAR(std::remainder(yaw_n - std::atan2(north.y(), north.x()), 2 * kPi), 0.0, 1e-4)
        << place.name;
    EXPECT_NEAR(std::remainder(yaw_e - std::atan2(east.y(), east.x()), 2 * kPi), 0.0, 1e-4)
        << place.name;
  }
}

TEST(Georeference, HeadingAtTheOrigin) {
  const Georeference enu(Origin(ProjectorType::kLocalCartesian, 35.0, 139.0, 0.0));
  EXPECT_NEAR(enu.MapYawFromHeading(0.0, {35.0, 139.0, 0.0}), kPi / 2, 1e-9);
  EXPECT_NEAR(enu.MapYawFromHeading(90.0, {35.0, 139.0, 0.0}), 0.0, 1e-9);
  // UTM zone 54 has its central meridian at 141 E: west of it, grid north is rotated
  // counter-clockwise from true north (convergence ~ -sin(lat) * dlon = -1.15 deg).
  const Georeference utm(Origin(ProjectorType::kLocalCartesianUTM, 35.0, 139.0, 0.0));
  const double convergence_deg =
      (utm.MapYawFromHeading(0.0, {35.0, 139.0, 0.0}) - kPi / 2) * 180 / kPi;
  EXPECT_NEAR(convergence_deg, -std::sin(35.0 * kPi / 180) * 2.0, 0.01);
}

TEST(Georeference, LevelCameraLooksAlongTheHeading) {
  const Georeference enu(Origin(ProjectorType::kLocalCartesian, 35.0, 139.0, 10.0));
  // 100 m north of the origin, heading east: the camera centre is at map (0, ~100, 0), its
  // optical axis (z) along map +x (east), its y axis down.
  const Eigen::Vector3d lla(35.0 + 100.0 / 110940.0, 139.0, 10.0);
  const Eigen::Isometry3d cam_from_map = enu.LevelCamFromMap(lla, 90.0);
  const Eigen::Isometry3d map_from_cam = cam_from_map.inverse();
  EXPECT_NEAR(map_from_cam.translation().y(), 100.0, 0.5);
  EXPECT_NEAR(map_from_cam.translation().x(), 0.0, 1e-3);
  EXPECT_LT((map_from_cam.linear().col(2) - Eigen::Vector3d::UnitX()).norm(), 1e-4);
  EXPECT_LT((map_from_cam.linear().col(1) + Eigen::Vector3d::UnitZ()).norm(), 1e-9);
  EXPECT_NEAR(map_from_cam.linear().determinant(), 1.0, 1e-12);
  // A point 5 m east of the camera lies 5 m straight ahead.
  const Eigen::Vector3d ahead =
      cam_from_map * (map_from_cam.translation() + Eigen::Vector3d(5.0, 0.0, 0.0));
  EXPECT_LT((ahead - Eigen::Vector3d(0.0, 0.0, 5.0)).norm(), 1e-3);
}

// The WGS84 pose result.json gives (CameraWgs84Pose) is the --prior-wgs84 input (LevelCamFromMap)
// again, below 1 mm, and turns back into the same camera pose.
TEST_P(RoundTrip, CameraWgs84PoseInvertsLevelCamFromMap) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> d(-0.03, 0.03), heading(0.0, 360.0);
  for (const Place& place : kPlaces) {
    const Georeference geo(Origin(GetParam(), place.lat, place.lon, place.alt));
    for (int i = 0; i < 50; ++i) {
      const Eigen::Vector3d lla(place.lat + d(rng), place.lon + d(rng), place.alt + 100 * d(rng));
      const double heading_deg = heading(rng);
      const Eigen::Isometry3d cam_from_map = geo.LevelCamFromMap(lla, heading_deg);
      const Wgs84Pose pose = geo.CameraWgs84Pose(cam_from_map);
      const Eigen::Vector3d p = geo.MapFromWgs84(lla);
      ASSERT_LT((geo.MapFromWgs84(pose.lat_lon_alt) - p).norm(), 1e-3) << place.name;
      EXPECT_NEAR(pose.lat_lon_alt.z(), lla.z(), 1e-3) << place.name;
      EXPECT_NEAR(std::remainder(pose.heading_deg - heading_deg, 360.0), 0.0, 1e-7) << place.name;
      EXPECT_GE(pose.heading_deg, 0.0);
      EXPECT_LT(pose.heading_deg, 360.0);
      const Eigen::Isometry3d back = geo.LevelCamFromMap(pose.lat_lon_alt, pose.heading_deg);
      EXPECT_LT((back.inverse().translation() - p).norm(), 1e-3) << place.name;
      EXPECT_LT((back.linear() - cam_from_map.linear()).norm(), 1e-9) << place.name;
    }
  }
}

TEST(Georeference, HeadingFromMapYawLiterals) {
  const Georeference enu(Origin(ProjectorType::kLocalCartesian, 35.0, 139.0, 0.0));
  EXPECT_NEAR(enu.HeadingFromMapYaw(kPi / 2, {35.0, 139.0, 0.0}), 0.0, 1e-9);  // map +y: north
  EXPECT_NEAR(enu.HeadingFromMapYaw(0.0, {35.0, 139.0, 0.0}), 90.0, 1e-9);     // map +x: east
  EXPECT_NEAR(enu.HeadingFromMapYaw(-kPi / 2, {35.0, 139.0, 0.0}), 180.0, 1e-9);
  EXPECT_NEAR(enu.HeadingFromMapYaw(kPi, {35.0, 139.0, 0.0}), 270.0, 1e-9);
}

TEST(Georeference, LocalThrows) {
  const Georeference local{ProjectorInfo{}};
  EXPECT_FALSE(local.georeferenced());
  EXPECT_THROW(local.MapFromWgs84({0, 0, 0}), std::logic_error);
  EXPECT_THROW(local.Wgs84FromMap({0, 0, 0}), std::logic_error);
}

TEST(ProjectorInfoYaml, RoundTrip) {
  const std::string path = TempPath("roundtrip.yaml");
  for (ProjectorType type :
       {ProjectorType::kLocal, ProjectorType::kLocalCartesian, ProjectorType::kLocalCartesianUTM}) {
    const ProjectorInfo in =
        type == ProjectorType::kLocal
            ? ProjectorInfo{}
            : Origin(type, -33.868812345678901, 151.20931234567891, 58.123456789);
    WriteProjectorInfo(path, in);
    const ProjectorInfo out = ReadProjectorInfo(path);
    EXPECT_EQ(out.type, in.type);
    EXPECT_EQ(out.origin_latitude_deg, in.origin_latitude_deg);
    EXPECT_EQ(out.origin_longitude_deg, in.origin_longitude_deg);
    EXPECT_EQ(out.origin_altitude_m, in.origin_altitude_m);
  }
  // No temporary files left next to the target.
  int files = 0;
  for (const auto& e :
       std::filesystem::directory_iterator(std::filesystem::path(path).parent_path())) {
    files += e.path().filename().string().rfind("roundtrip.yaml", 0) == 0;
  }
  EXPECT_EQ(files, 1);
}

TEST(ProjectorInfoYaml, ReadsAutowareFile) {
  const std::string path = TempPath("autoware.yaml");
  WriteText(path,
            "projector_type: LocalCartesianUTM\nvertical_datum: WGS84\nmap_origin:\n"
            "  latitude: 35.23808753540768\n  longitude: 139.9009591876285\n  altitude: 0\n");
  const ProjectorInfo info = ReadProjectorInfo(path);
  EXPECT_EQ(info.type, ProjectorType::kLocalCartesianUTM);
  EXPECT_DOUBLE_EQ(info.origin_latitude_deg, 35.23808753540768);
  EXPECT_DOUBLE_EQ(info.origin_longitude_deg, 139.9009591876285);
  EXPECT_EQ(info.origin_altitude_m, 0.0);
}

TEST(ProjectorInfoYaml, MalformedFilesNameFileAndField) {
  const std::string path = TempPath("bad.yaml");
  const auto expect = [&](const std::string& text, const std::string& field) {
    WriteText(path, text);
    test::ExpectError([&] { ReadProjectorInfo(path); }, {path, field});
  };
  expect("projector_type: LocalCartesian\nmap_origin:\n  longitude: 1\n  altitude: 2\n",
         "map_origin.latitude");
  expect(
      "projector_type: LocalCartesian\nmap_origin:\n  latitude: 95\n  longitude: 1\n  altitude: "
      "2\n",
      "latitude");
  expect(
      "projector_type: LocalCartesian\nmap_origin:\n  latitude: 5\n  longitude: abc\n  altitude: "
      "2\n",
      "map_origin.longitude");
  expect("projector_type: MGRS\nmgrs_grid: 54SUE\n", "projector_type");
  expect("vertical_datum: WGS84\n", "projector_type");
  expect("projector_type: LocalCartesian\n", "map_origin");
  expect("projector_type: Local\nvertical_datum: EGM96\n", "vertical_datum");
  expect("projector_type: [unclosed\n", "malformed");
  test::ExpectError([] { ReadProjectorInfo(TempPath("does_not_exist.yaml")); },
                    {"does_not_exist.yaml"});
}

TEST(ProjectorInfo, CheckNamesField) {
  test::ExpectError([] { Origin(ProjectorType::kLocalCartesian, 0, 200, 0).Check(); },
                    {"longitude"});
  test::ExpectError([] { Origin(ProjectorType::kLocalCartesianUTM, 85, 0, 0).Check(); },
                    {"latitude"});
  EXPECT_NO_THROW(Origin(ProjectorType::kLocalCartesian, 85, 0, 0).Check());
}

}  // namespace
}  // namespace camreloc
