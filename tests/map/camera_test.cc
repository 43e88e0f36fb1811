#include "map/camera.h"

#include <gtest/gtest.h>

#include <random>

namespace camreloc {
namespace {

Camera MakeCamera(CameraModel model, std::vector<double> dist) {
  Camera c = Camera::Pinhole(1242, 375, 721.5, 721.5, 609.6, 172.9);
  c.model = model;
  c.dist = std::move(dist);
  return c;
}

TEST(Camera, PinholeProjectsLiteralValue) {
  const Camera c = MakeCamera(CameraModel::kPinhole, {});
  Eigen::Vector2d uv;
  ASSERT_TRUE(c.Project({1.0, -0.5, 10.0}, &uv));
  EXPECT_NEAR(uv.x(), 609.6 + 72.15, 1e-9);
  EXPECT_NEAR(uv.y(), 172.9 - 36.075, 1e-9);
  EXPECT_FALSE(c.Project({0.0, 0.0, -1.0}, &uv));
}

class CameraRoundTrip : public ::testing::TestWithParam<Camera> {};

TEST_P(CameraRoundTrip, UnprojectInvertsProject) {
  const Camera c = GetParam();
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> u(0.0, c.width - 1.0), v(0.0, c.height - 1.0);
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector2d uv(u(rng), v(rng));
    const Eigen::Vector3d ray = c.Unproject(uv);
    Eigen::Vector2d back;
    ASSERT_TRUE(c.Project(ray * 7.0, &back));
    EXPECT_NEAR((back - uv).norm(), 0.0, 1e-6) << "pixel " << uv.transpose();
  }
}

INSTANTIATE_TEST_SUITE_P(
    Models, CameraRoundTrip,
    ::testing::Values(MakeCamera(CameraModel::kPinhole, {}),
                      MakeCamera(CameraModel::kRadTan, {-0.1, 0.02, 0.001, -0.0005}),
                      MakeCamera(CameraModel::kRadTan, {-0.2, 0.05, 0.0, 0.0, -0.005}),
                      MakeCamera(CameraModel::kFisheye, {0.05, -0.01, 0.002, -0.0003})));

TEST(Camera, RadTanMatchesClosedForm) {
  const Camera c = MakeCamera(CameraModel::kRadTan, {-0.2, 0.05, 0.001, 0.002, 0.01});
  const double x = 0.3, y = -0.1, r2 = x * x + y * y;
  const double radial = 1 - 0.2 * r2 + 0.05 * r2 * r2 + 0.01 * r2 * r2 * r2;
  const double xd = x * radial + 2 * 0.001 * x * y + 0.002 * (r2 + 2 * x * x);
  const double yd = y * radial + 0.001 * (r2 + 2 * y * y) + 2 * 0.002 * x * y;
  const Eigen::Vector2d d = c.Distort({x, y});
  EXPECT_NEAR(d.x(), xd, 1e-12);
  EXPECT_NEAR(d.y(), yd, 1e-12);
}

TEST(Camera, CheckNamesTheBadField) {
  Camera c = MakeCamera(CameraModel::kRadTan, {0.1, 0.2, 0.3});
  try {
    c.Check();
    FAIL() << "expected an exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("distortion"), std::string::npos) << e.what();
  }
  c = MakeCamera(CameraModel::kPinhole, {});
  c.width = 0;
  EXPECT_THROW(c.Check(), std::invalid_argument);
  c = MakeCamera(CameraModel::kPinhole, {});
  c.fx = std::nan("");
  EXPECT_THROW(c.Check(), std::invalid_argument);
  EXPECT_THROW(CameraModelFromString("kannala"), std::invalid_argument);
}

TEST(Camera, ScaledKeepsRaysThroughPixelCentres) {
  const Camera c = MakeCamera(CameraModel::kPinhole, {});
  const Camera half = c.Scaled(0.5);
  EXPECT_EQ(half.width, 621);
  Eigen::Vector2d uv, uv_half;
  ASSERT_TRUE(c.Project({2.0, 1.0, 9.0}, &uv));
  ASSERT_TRUE(half.Project({2.0, 1.0, 9.0}, &uv_half));
  EXPECT_NEAR(uv_half.x() + 0.5, (uv.x() + 0.5) * 0.5, 1e-9);
  EXPECT_NEAR(uv_half.y() + 0.5, (uv.y() + 0.5) * 0.5, 1e-9);
}

}  // namespace
}  // namespace camreloc
