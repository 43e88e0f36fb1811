#include "map/render/renderer.h"

#include <gtest/gtest.h>

#include <random>

#include "test_support.h"

namespace camreloc {
namespace {

Camera SmallCamera() { return Camera::Pinhole(64, 48, 50.0, 50.0, 31.5, 23.5); }

std::shared_ptr<PointCloud> CloudOf(const std::vector<Eigen::Vector3f>& pts,
                                    const std::vector<float>& intensity) {
  auto cloud = std::make_shared<PointCloud>();
  for (std::size_t i = 0; i < pts.size(); ++i) cloud->Add(pts[i], intensity[i]);
  return cloud;
}

RenderOptions NoSplat() {
  RenderOptions o;
  o.surface_spacing_m = 0.0;
  o.fill_holes = false;
  return o;
}

TEST(Renderer, SinglePointLandsOnExactPixelAndDepth) {
  // Camera at map origin looking along map +z (identity pose): (0.2, -0.1, 5) -> (33.5, 22.5).
  const auto cloud = CloudOf({{0.2f, -0.1f, 5.0f}}, {0.75f});
  const RenderedView view =
      Render(NoSplat(), SmallCamera(), Eigen::Isometry3d::Identity(), {cloud});
  EXPECT_EQ(view.num_points_in_view, 1u);
  // u = 50*0.04 + 31.5 = 33.5 -> rounds to 34 (half-up), v = 50*(-0.02) + 23.5 = 22.5 -> 23.
  EXPECT_FLOAT_EQ(view.depth.at<float>(23, 34), 5.0f);
  EXPECT_FLOAT_EQ(view.intensity.at<float>(23, 34), 0.75f);
  EXPECT_EQ(view.index.at<int32_t>(23, 34), 0);
  EXPECT_EQ(cv::countNonZero(view.index >= 0), 1);
}

TEST(Renderer, PoseMovesThePoint) {
  const auto cloud = CloudOf({{0.0f, 0.0f, 10.0f}}, {0.5f});
  // Camera shifted 1 m along map +x: the point appears 5 px left of the centre.
  Eigen::Isometry3d map_from_cam = Eigen::Isometry3d::Identity();
  map_from_cam.translation() = Eigen::Vector3d(1.0, 0.0, 0.0);
  const RenderedView view = Render(NoSplat(), SmallCamera(), map_from_cam.inverse(), {cloud});
  EXPECT_FLOAT_EQ(view.depth.at<float>(24, 27), 10.0f);  // u = 31.5 - 5 = 26.5 -> 27
}

TEST(Renderer, NearPlaneHidesFarPoint) {
  // A near plane at z = 4 m sampled every 0.25 m (3.125 px apart at fx = 50) and one far point
  // that projects into a gap between plane samples.
  std::vector<Eigen::Vector3f> pts;
  std::vector<float> inten;
  for (int i = 0; i <= 8; ++i) {
    for (int j = 0; j <= 8; ++j) {
      pts.emplace_back(-1.0f + 0.25f * i, -1.0f + 0.25f * j, 4.0f);
      inten.push_back(0.2f);
    }
  }
  pts.emplace_back(0.6f, 0.6f, 20.0f);  // pixel (33, 25): between plane columns 32/35, rows 24/27
  inten.push_back(1.0f);
  const auto cloud = CloudOf(pts, inten);
  const int far_index = static_cast<int>(pts.size()) - 1;
  // Without splats the far point shows through the gaps between plane samples.
  const RenderedView bare =
      Render(NoSplat(), SmallCamera(), Eigen::Isometry3d::Identity(), {cloud});
  EXPECT_EQ(bare.index.at<int32_t>(25, 33), far_index);
  RenderOptions splat;
  splat.surface_spacing_m = 0.25;
  splat.fill_holes = false;
  const RenderedView view = Render(splat, SmallCamera(), Eigen::Isometry3d::Identity(), {cloud});
  EXPECT_EQ(cv::countNonZero(view.index == far_index), 0) << "far point visible through the plane";
  // The plane's footprint (u 19..44, v 11..36) is closed: every pixel has depth 4.
  for (int v = 12; v <= 35; ++v) {
    for (int u = 20; u <= 43; ++u)
      EXPECT_FLOAT_EQ(view.depth.at<float>(v, u), 4.0f) << u << "," << v;
  }
}

TEST(Renderer, ZBufferKeepsNearestOfCoincidentPoints) {
  const auto a = CloudOf({{0.0f, 0.0f, 8.0f}}, {0.1f});
  const auto b = CloudOf({{0.0f, 0.0f, 3.0f}}, {0.9f});
  const RenderedView view = Render(NoSplat(), SmallCamera(), Eigen::Isometry3d::Identity(), {a, b});
  // Global index: cloud b's point 0 is index 1.
  EXPECT_EQ(view.index.at<int32_t>(24, 32), 1);
  EXPECT_FLOAT_EQ(view.depth.at<float>(24, 32), 3.0f);
  Eigen::Vector3f p;
  bool filled = true;
  ASSERT_TRUE(view.PointAt(32, 24, false, &p, &filled));
  EXPECT_FALSE(filled);
  EXPECT_FLOAT_EQ(p.z(), 3.0f);
}

TEST(Renderer, FillMaskAndNearestNeighbourFill) {
  const auto cloud = CloudOf({{-0.5f, 0.0f, 5.0f}, {0.5f, 0.0f, 10.0f}}, {0.3f, 0.6f});
  RenderOptions o = NoSplat();
  o.fill_holes = true;
  o.max_fill_distance_px = 20.0;
  const RenderedView view = Render(o, SmallCamera(), Eigen::Isometry3d::Identity(), {cloud});
  // Measured pixels: (26.5->27, 23.5->24) and (34, 24).
  ASSERT_EQ(view.index.at<int32_t>(24, 27), 0);
  ASSERT_EQ(view.index.at<int32_t>(24, 34), 1);
  EXPECT_EQ(cv::countNonZero(view.measured_mask), 2);
  EXPECT_EQ(view.measured_mask.at<uint8_t>(24, 27), 255);
  EXPECT_EQ(view.measured_mask.at<uint8_t>(20, 20), 0);
  // Every filled pixel takes the nearest measured pixel (brute-force oracle).
  for (int v = 0; v < 48; ++v) {
    for (int u = 0; u < 64; ++u) {
      const double d0 = std::hypot(u - 27, v - 24), d1 = std::hypot(u - 34, v - 24);
      const double d = std::min(d0, d1);
      if (std::abs(d0 - d1) < 1.0) continue;  // ties / mask approximation
      const int32_t expected = d > 20.0 ? -1 : (d0 < d1 ? 0 : 1);
      if (std::abs(d - 20.0) < 1.0) continue;
      EXPECT_EQ(view.filled_index.at<int32_t>(v, u), expected) << u << "," << v;
    }
  }
  Eigen::Vector3f p;
  bool filled = false;
  ASSERT_TRUE(view.PointAt(25, 24, true, &p, &filled));
  EXPECT_TRUE(filled);
  EXPECT_FLOAT_EQ(p.z(), 5.0f);
  EXPECT_FALSE(view.PointAt(25, 24, false, &p, &filled));
}

TEST(Renderer, LazyFillMatchesFullFill) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<float> xy(-3.0f, 3.0f), z(4.0f, 30.0f);
  auto cloud = std::make_shared<PointCloud>();
  for (int i = 0; i < 60; ++i) cloud->Add({xy(rng), xy(rng), z(rng)}, 0.5f);
  RenderOptions o = NoSplat();
  const RenderedView lazy = Render(o, SmallCamera(), Eigen::Isometry3d::Identity(), {cloud});
  o.fill_holes = true;
  o.max_fill_distance_px = 1000.0;
  const RenderedView full = Render(o, SmallCamera(), Eigen::Isometry3d::Identity(), {cloud});
  int compared = 0;
  for (int v = 0; v < 48; v += 3) {
    for (int u = 0; u < 64; u += 3) {
      Eigen::Vector3f a, b;
      ASSERT_TRUE(lazy.PointAt(u, v, true, &a, nullptr));
      ASSERT_TRUE(full.PointAt(u, v, true, &b, nullptr));
      // Both are nearest neighbours; with ties they may differ, so compare pixel distances.
      Eigen::Vector2d pa, pb;
      ASSERT_TRUE(SmallCamera().Project(a.cast<double>(), &pa));
      ASSERT_TRUE(SmallCamera().Project(b.cast<double>(), &pb));
      const Eigen::Vector2d q(u, v);
      EXPECT_NEAR((pa.array().round().matrix() - q).norm(),
                  (pb.array().round().matrix() - q).norm(), 1.01);
      ++compared;
    }
  }
  EXPECT_GT(compared, 100);
}

TEST(Renderer, DistortedCameraMatchesCameraProject) {
  Camera c = SmallCamera();
  c.model = CameraModel::kRadTan;
  c.dist = {-0.3, 0.1, 0.001, 0.001};
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<float> xy(-2.0f, 2.0f);
  auto cloud = std::make_shared<PointCloud>();
  for (int i = 0; i < 30; ++i) cloud->Add({xy(rng), xy(rng), 6.0f + i}, 0.5f);
  const RenderedView view = Render(NoSplat(), c, Eigen::Isometry3d::Identity(), {cloud});
  for (std::size_t i = 0; i < cloud->size(); ++i) {
    Eigen::Vector2d uv;
    ASSERT_TRUE(c.Project(cloud->points[i].cast<double>(), &uv));
    if (!c.InImage(uv)) continue;
    const int u = static_cast<int>(uv.x() + 0.5), v = static_cast<int>(uv.y() + 0.5);
    EXPECT_LE(view.depth.at<float>(v, u), cloud->points[i].z() + 1e-4f);
    EXPECT_GT(view.depth.at<float>(v, u), 0.0f);
  }
}

// A spinning-LiDAR scan stored ring by ring (as real scans are), in the camera frame (z forward,
// y down): the ground 1.7 m below and walls 6 m to either side, with range noise.
std::shared_ptr<PointCloud> RingScan(int beams, int azimuths, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  auto cloud = std::make_shared<PointCloud>();
  for (int b = 0; b < beams; ++b) {
    const float elev = (2.0f - 26.0f * b / (beams - 1)) * static_cast<float>(M_PI) / 180.0f;
    for (int a = 0; a < azimuths; ++a) {
      const float az = (-50.0f + 100.0f * a / azimuths) * static_cast<float>(M_PI) / 180.0f;
      const Eigen::Vector3f ray(std::cos(elev) * std::sin(az), -std::sin(elev),
                                std::cos(elev) * std::cos(az));
      float t = 60.0f / ray.z();
      if (ray.y() > 0.0f) t = std::min(t, 1.7f / ray.y());
      if (std::abs(ray.x()) > 1e-6f) t = std::min(t, 6.0f / std::abs(ray.x()));
      cloud->Add(ray * t * (1.0f + 0.004f * (unit(rng) - 0.5f)), unit(rng));
    }
  }
  return cloud;
}

TEST(Renderer, EveryKernelGivesTheScalarImages) {
  std::vector<RenderKernel> simd;
  for (RenderKernel k : {RenderKernel::kAvx2, RenderKernel::kAvx512}) {
    if (RenderKernelSupported(k)) simd.push_back(k);
  }
  if (simd.empty()) GTEST_SKIP() << "this CPU runs only the scalar kernel";
  const Camera kitti = test::KittiCamera().Scaled(0.5);
  Camera distorted = kitti;
  distorted.model = CameraModel::kRadTan;
  distorted.dist = {-0.3, 0.1, 0.001, -0.001};
  // Ring-ordered scans (runs of splats sharing rows), a shuffled copy (no runs), a cloud whose size
  // is no multiple of 16 with a NaN point, an empty cloud, and a patch at the image's corner.
  const auto rings = RingScan(32, 700, 1);
  auto shuffled = std::make_shared<PointCloud>(*rings);
  std::mt19937_64 rng(2);
  for (std::size_t i = shuffled->size() - 1; i > 0; --i) {
    const std::size_t j = std::uniform_int_distribution<std::size_t>(0, i)(rng);
    std::swap(shuffled->points[i], shuffled->points[j]);
    std::swap(shuffled->intensity[i], shuffled->intensity[j]);
  }
  auto odd = RingScan(5, 99, 3);
  odd->points[17] = Eigen::Vector3f(std::nanf(""), 0.0f, 5.0f);
  const auto empty = std::make_shared<PointCloud>();
  // A patch in the image's bottom-right corner, row by row (the kernels' end-of-buffer paths),
  // given in the camera frame and mapped into the map frame for each pose below.
  PointCloud corner_in_cam;
  for (int row = 0; row < 12; ++row) {
    for (int col = 0; col < 24; ++col) {
      corner_in_cam.Add({2.40f + 0.01f * col, 0.70f + 0.012f * row, 3.0f + 0.001f * col}, 0.5f);
    }
  }
  const std::vector<std::vector<std::shared_ptr<const PointCloud>>> scenes = {
      {rings}, {shuffled}, {odd, empty, rings}, {nullptr}};
  int compared = 0;
  for (const auto& scene : scenes) {
    for (const Camera& camera : {kitti, distorted}) {
      for (const double yaw : {0.0, 0.3}) {
        Eigen::Isometry3d cam_from_map = Eigen::Isometry3d::Identity();
        cam_from_map.linear() =
            Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitY()).toRotationMatrix() *
            Eigen::AngleAxisd(0.05, Eigen::Vector3d::UnitX()).toRotationMatrix();
        cam_from_map.translation() << 0.2, 0.1, -0.5;
        std::vector<std::shared_ptr<const PointCloud>> clouds = scene;
        if (!scene[0]) {
          clouds[0] =
              std::make_shared<PointCloud>(Transformed(corner_in_cam, cam_from_map.inverse()));
        }
        // Default splats, and wide ones (r up to 20: wider than the SIMD run window).
        for (const int max_r : {4, 20}) {
          RenderOptions options;
          options.max_splat_radius_px = max_r;
          options.surface_spacing_m = max_r > 4 ? 0.4 : 0.1;
          options.kernel = RenderKernel::kScalar;
          const RenderedView want = Render(options, camera, cam_from_map, clouds);
          ASSERT_GT(cv::countNonZero(want.index >= 0), 200);
          for (RenderKernel k : simd) {
            options.kernel = k;
            const RenderedView got = Render(options, camera, cam_from_map, clouds);
            const std::string what = std::string(RenderKernelName(k)) + " yaw " +
                                     std::to_string(yaw) + " max_r " + std::to_string(max_r);
            EXPECT_EQ(cv::countNonZero(got.depth != want.depth), 0) << what;
            EXPECT_EQ(cv::countNonZero(got.intensity != want.intensity), 0) << what;
            EXPECT_EQ(cv::countNonZero(got.index != want.index), 0) << what;
            EXPECT_EQ(cv::countNonZero(got.filled_index != want.filled_index), 0) << what;
            EXPECT_EQ(got.num_points_in_view, want.num_points_in_view) << what;
            ++compared;
          }
        }
      }
    }
  }
  EXPECT_EQ(compared, 32 * static_cast<int>(simd.size()));
}

TEST(Renderer, SplittingTheCloudsDoesNotChangeTheImages) {
  // 44,800 ring-ordered points (more than one drawing chunk), as one cloud and as three whose
  // boundaries fall elsewhere: the same points in the same order, so the same images and indices.
  const auto whole = RingScan(64, 700, 4);
  std::vector<std::shared_ptr<const PointCloud>> parts;
  for (const auto& [begin, end] : std::vector<std::pair<std::size_t, std::size_t>>{
           {0, 12345}, {12345, 40001}, {40001, whole->size()}}) {
    auto part = std::make_shared<PointCloud>();
    for (std::size_t i = begin; i < end; ++i) part->Add(whole->points[i], whole->intensity[i]);
    parts.push_back(part);
  }
  RenderOptions options;
  options.fill_holes = false;
  const Camera camera = test::KittiCamera().Scaled(0.5);
  const RenderedView one = Render(options, camera, Eigen::Isometry3d::Identity(), {whole});
  const RenderedView three = Render(options, camera, Eigen::Isometry3d::Identity(), parts);
  ASSERT_GT(cv::countNonZero(one.index >= 0), 10000);
  EXPECT_EQ(cv::countNonZero(one.depth != three.depth), 0);
  EXPECT_EQ(cv::countNonZero(one.intensity != three.intensity), 0);
  EXPECT_EQ(cv::countNonZero(one.index != three.index), 0);
  EXPECT_EQ(one.num_points_in_view, three.num_points_in_view);
}

TEST(Renderer, RejectsBadInput) {
  const auto cloud = CloudOf({{0.0f, 0.0f, 5.0f}}, {0.5f});
  RenderOptions o;
  o.max_depth_m = 0.1;
  EXPECT_THROW(Render(o, SmallCamera(), Eigen::Isometry3d::Identity(), {cloud}),
               std::invalid_argument);
  Camera c = SmallCamera();
  c.height = -1;
  EXPECT_THROW(Render(RenderOptions{}, c, Eigen::Isometry3d::Identity(), {cloud}),
               std::invalid_argument);
  Eigen::Isometry3d nan_pose = Eigen::Isometry3d::Identity();
  nan_pose(0, 3) = std::nan("");
  EXPECT_THROW(Render(RenderOptions{}, SmallCamera(), nan_pose, {cloud}), std::invalid_argument);
  RenderOptions bad_kernel;
  bad_kernel.kernel = static_cast<RenderKernel>(99);
  EXPECT_THROW(Render(bad_kernel, SmallCamera(), Eigen::Isometry3d::Identity(), {cloud}),
               std::invalid_argument);
  EXPECT_TRUE(RenderKernelSupported(RenderKernel::kScalar));
}

TEST(Renderer, ColorizeAndOverlayKeepImageSize) {
  const auto cloud = CloudOf({{0.0f, 0.0f, 5.0f}}, {0.5f});
  const RenderedView view =
      Render(NoSplat(), SmallCamera(), Eigen::Isometry3d::Identity(), {cloud});
  const cv::Mat colour = ColorizeDepth(view.depth, 50.0);
  EXPECT_EQ(colour.type(), CV_8UC3);
  EXPECT_EQ(colour.at<cv::Vec3b>(0, 0), cv::Vec3b(0, 0, 0));
  EXPECT_NE(colour.at<cv::Vec3b>(24, 32), cv::Vec3b(0, 0, 0));
  const cv::Mat overlay = DrawOverlay(view, cv::Mat(48, 64, CV_8U, cv::Scalar(128)), 50.0);
  EXPECT_EQ(overlay.size(), cv::Size(64, 48));
  EXPECT_EQ(overlay.at<cv::Vec3b>(0, 0), cv::Vec3b(128, 128, 128));
}

}  // namespace
}  // namespace camreloc
