// camreloc_bench: renderer, map-store and dense-matcher speed (Google Benchmark). Run
// single-threaded:
//   build/tests/bench/camreloc_bench --benchmark_counters_tabular=true
// BM_ProjectBare is the floor the renderer is compared with: the same points through transform,
// pinhole projection and a one-pixel z-buffer, nothing else.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>

#include "apps/process_setup.h"
#include "localize/matchers/dense_matcher.h"
#include "localize/matchers/template_correlation.h"
#include "map/io/frames_io.h"
#include "map/io/scan_io.h"
#include "map/render/renderer.h"
#include "map/store/tiled_map.h"

namespace camreloc {
namespace {

Camera KittiCamera() { return Camera::Pinhole(1242, 375, 721.5377, 721.5377, 609.5593, 172.854); }

// A 64-beam spinning LiDAR (KITTI geometry: +2 to -24.8 deg, 1.73 m above the road) in a street
// with facades 8 m to either side and a wall 80 m ahead, sampled only inside the camera's +-45 deg
// field of view, ring by ring as a real scan is stored: n points in the camera frame (z forward, y
// down).
std::shared_ptr<PointCloud> StreetCloud(std::size_t n) {
  constexpr int kBeams = 64;
  const int azimuths = static_cast<int>(n / kBeams);
  std::mt19937_64 rng(1);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  auto cloud = std::make_shared<PointCloud>();
  cloud->Reserve(n);
  for (int b = 0; b < kBeams; ++b) {
    const float elev = (2.0f - 26.8f * b / (kBeams - 1)) * static_cast<float>(M_PI) / 180.0f;
    for (int a = 0; a < azimuths; ++a) {
      const float az = (-45.0f + 90.0f * a / azimuths) * static_cast<float>(M_PI) / 180.0f;
      // Ray in the lidar frame (x forward, y left, z up).
      const Eigen::Vector3f ray(std::cos(elev) * std::cos(az), std::cos(elev) * std::sin(az),
                                std::sin(elev));
      float t = 80.0f / ray.x();
      if (ray.z() < 0.0f) t = std::min(t, -1.73f / ray.z());
      if (std::abs(ray.y()) > 1e-6f) t = std::min(t, 8.0f / std::abs(ray.y()));
      const Eigen::Vector3f p = ray * t * (1.0f + 0.002f * (unit(rng) - 0.5f));
      cloud->Add({-p.y(), -p.z(), p.x()}, unit(rng));
    }
  }
  while (cloud->size() < n) cloud->Add(cloud->points[cloud->size() % (kBeams * azimuths)], 0.5f);
  return cloud;
}

// The bare loop: transform, pinhole projection, one-pixel depth z-buffer.
void BareLoop(const PointCloud& cloud, const Camera& cam, std::vector<float>* zbuf) {
  std::fill(zbuf->begin(), zbuf->end(), 0.0f);
  const float fx = cam.fx, fy = cam.fy, cx = cam.cx, cy = cam.cy;
  const Eigen::Isometry3f cam_from_map = Eigen::Isometry3f::Identity();
  const Eigen::Matrix3f R = cam_from_map.linear();
  const Eigen::Vector3f t = cam_from_map.translation();
  for (const Eigen::Vector3f& q : cloud.points) {
    const Eigen::Vector3f p = R * q + t;
    if (!(p.z() > 0.5f && p.z() < 150.0f)) continue;
    const float u = fx * p.x() / p.z() + cx, v = fy * p.y() / p.z() + cy;
    if (!(u >= -0.5f && v >= -0.5f && u < cam.width - 0.5f && v < cam.height - 0.5f)) continue;
    float& d = (*zbuf)[static_cast<int>(v + 0.5f) * cam.width + static_cast<int>(u + 0.5f)];
    if (d == 0.0f || p.z() < d) d = p.z();
  }
  benchmark::DoNotOptimize(zbuf->data());
  benchmark::ClobberMemory();
}

double MeanMs(const std::function<void()>& f, int reps) {
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < reps; ++i) f();
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count() /
         reps;
}

void BM_ProjectBare(benchmark::State& state) {
  const auto cloud = StreetCloud(static_cast<std::size_t>(state.range(0)));
  const Camera cam = KittiCamera();
  std::vector<float> zbuf(static_cast<std::size_t>(cam.width) * cam.height);
  for (auto _ : state) BareLoop(*cloud, cam, &zbuf);
  state.counters["points"] = static_cast<double>(cloud->size());
}

void RenderCase(benchmark::State& state, bool fill,
                double surface_spacing_m = RenderOptions{}.surface_spacing_m,
                RenderKernel kernel = RenderKernel::kAuto) {
  const auto cloud = StreetCloud(static_cast<std::size_t>(state.range(0)));
  RenderOptions options;
  options.fill_holes = fill;
  options.surface_spacing_m = surface_spacing_m;
  options.kernel = kernel;
  if (!RenderKernelSupported(kernel)) {
    state.SkipWithError("this CPU lacks the kernel's instructions");
    return;
  }
  RenderedView view;
  for (auto _ : state) {
    Render(options, KittiCamera(), Eigen::Isometry3d::Identity(), {cloud}, &view);
    benchmark::DoNotOptimize(view.depth.data);
  }
  // Ratio to the bare loop over the same points: 40 pairs of back-to-back blocks (about 5 ms of
  // each, after one untimed call), so that both sides of a pair run under the same conditions on
  // a shared or throttled CPU; x_bare is the median of the pairs' ratios, bare_ms the median bare
  // block.
  const Camera cam = KittiCamera();
  std::vector<float> zbuf(static_cast<std::size_t>(cam.width) * cam.height);
  const double per_call_ms = MeanMs([&] { BareLoop(*cloud, cam, &zbuf); }, 3);
  const int reps = std::clamp(static_cast<int>(5.0 / std::max(per_call_ms, 1e-3)), 2, 100);
  const auto bare_call = [&] { BareLoop(*cloud, cam, &zbuf); };
  const auto full_call = [&] {
    Render(options, cam, Eigen::Isometry3d::Identity(), {cloud}, &view);
  };
  std::vector<double> ratios, bare_blocks;
  for (int pair = 0; pair < 40; ++pair) {
    bare_call();  // each block starts warm: one untimed call
    const double bare = MeanMs(bare_call, reps);
    full_call();
    const double full = MeanMs(full_call, reps);
    ratios.push_back(full / bare);
    bare_blocks.push_back(bare);
  }
  const auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  state.counters["x_bare"] = median(ratios);
  state.counters["bare_ms"] = median(bare_blocks);
  state.counters["points"] = static_cast<double>(cloud->size());
  state.counters["measured_px"] = cv::countNonZero(view.index >= 0);
}

// Full render: transform, projection, depth-dependent splats, z-buffer of depth, intensity and
// point index (what the localizer uses; hole fill is lazy per lifted match).
void BM_RenderFull(benchmark::State& state) { RenderCase(state, false); }
// The same plus the dense nearest-neighbour fill of every empty pixel (pictures, training pairs).
void BM_RenderWithFill(benchmark::State& state) { RenderCase(state, true); }
// Without splats (one pixel per point): the fixed cost of clearing and resolving the buffers.
void BM_RenderNoSplat(benchmark::State& state) { RenderCase(state, false, 0.0); }

// The full render on each kernel (range(1): 1 scalar, 2 AVX2, 3 AVX-512), for CPUs without AVX-512.
void BM_RenderKernel(benchmark::State& state) {
  RenderCase(state, false, RenderOptions{}.surface_spacing_m,
             static_cast<RenderKernel>(state.range(1)));
  state.SetLabel(RenderKernelName(static_cast<RenderKernel>(state.range(1))));
}

BENCHMARK(BM_ProjectBare)->Arg(40000)->Arg(200000)->Arg(500000)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RenderFull)->Arg(40000)->Arg(200000)->Arg(500000)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RenderNoSplat)->Arg(40000)->Arg(200000)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RenderKernel)
    ->Args({40000, static_cast<int>(RenderKernel::kScalar)})
    ->Args({40000, static_cast<int>(RenderKernel::kAvx2)})
    ->Args({40000, static_cast<int>(RenderKernel::kAvx512)})
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RenderWithFill)->Arg(40000)->Arg(200000)->Unit(benchmark::kMillisecond);

// A 50M-point map on disk: a 2 km x 200 m corridor of 20 m tiles (1000 tiles x 50k points),
// written once into the temp directory and reused by later runs.
std::string LargeMapDir() {
  const std::string dir =
      (std::filesystem::temp_directory_path() / "camreloc_bench_map_50M").string();
  if (std::filesystem::exists(dir + "/pointcloud_map_metadata.yaml")) return dir;
  std::filesystem::create_directories(dir);
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<float> unit(0.0f, 1.0f);
  std::ofstream meta(dir + "/pointcloud_map_metadata.yaml.tmp");
  meta << "x_resolution: 20.0\ny_resolution: 20.0\n";
  for (int ix = 0; ix < 100; ++ix) {
    for (int iy = 0; iy < 10; ++iy) {
      PointCloud tile;
      tile.Reserve(50000);
      for (int i = 0; i < 50000; ++i) {
        tile.Add({20.0f * (ix + unit(rng)), 20.0f * (iy + unit(rng)), 3.0f * unit(rng)}, unit(rng));
      }
      const std::string name = std::to_string(ix) + "_" + std::to_string(iy) + ".pcd";
      WritePcdBinary(dir + "/" + name, tile);
      meta << name << ": [" << 20 * ix << ", " << 20 * iy << "]\n";
    }
  }
  meta.close();
  std::filesystem::rename(dir + "/pointcloud_map_metadata.yaml.tmp",
                          dir + "/pointcloud_map_metadata.yaml");
  return dir;
}

void BM_TileQueryWarm(benchmark::State& state) {
  TiledMap map(LargeMapDir());
  Camera cam = KittiCamera();
  // Camera at 1000 m along the corridor, 1.7 m high, looking along +x.
  Eigen::Isometry3d map_from_cam = Eigen::Isometry3d::Identity();
  map_from_cam.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  map_from_cam.translation() = Eigen::Vector3d(1000, 100, 1.7);
  const Eigen::Isometry3d cam_from_map = map_from_cam.inverse();
  std::size_t points = 0, tiles = 0;
  map.Tiles(map.TilesInFrustum(cam, cam_from_map, 100.0));  // warm the cache
  for (auto _ : state) {
    const std::vector<TilePtr> view = map.Tiles(map.TilesInFrustum(cam, cam_from_map, 100.0));
    tiles = view.size();
    points = 0;
    for (const auto& t : view) points += t->size();
    benchmark::DoNotOptimize(points);
  }
  state.counters["tiles"] = static_cast<double>(tiles);
  state.counters["points"] = static_cast<double>(points);
}
BENCHMARK(BM_TileQueryWarm)->Unit(benchmark::kMillisecond);

// The same 100 m view queried and rendered (what one localizer round costs in a large map).
void BM_TileQueryRenderWarm(benchmark::State& state) {
  TiledMap map(LargeMapDir());
  const Camera cam = KittiCamera();
  Eigen::Isometry3d map_from_cam = Eigen::Isometry3d::Identity();
  map_from_cam.linear() << 0, 0, 1, -1, 0, 0, 0, -1, 0;
  map_from_cam.translation() = Eigen::Vector3d(1000, 100, 1.7);
  const Eigen::Isometry3d cam_from_map = map_from_cam.inverse();
  RenderOptions options;
  options.fill_holes = false;
  options.max_depth_m = 100.0;
  RenderedView view;
  map.Tiles(map.TilesInFrustum(cam, cam_from_map, 100.0));
  for (auto _ : state) {
    Render(options, cam, cam_from_map, map.Tiles(map.TilesInFrustum(cam, cam_from_map, 100.0)),
           &view);
    benchmark::DoNotOptimize(view.depth.data);
  }
  state.counters["points_in_view"] = static_cast<double>(view.num_points_in_view);
}
BENCHMARK(BM_TileQueryRenderWarm)->Unit(benchmark::kMillisecond);

// The dense matcher's correlations: a 2-channel template of state.range(0) px over a window
// state.range(1) px wider (coarse: 21 over 33; fine: 41 over 49), OpenCV's DFT-based
// TM_CCOEFF_NORMED against the direct sum the matcher uses.
void CorrelationInputs(const benchmark::State& state, cv::Mat* image, cv::Mat* templ) {
  const int t = static_cast<int>(state.range(0)), w = t + static_cast<int>(state.range(1));
  cv::RNG rng(1);
  *image = cv::Mat(w, w, CV_32FC2);
  *templ = cv::Mat(t, t, CV_32FC2);
  rng.fill(*image, cv::RNG::UNIFORM, -1.0, 1.0);
  rng.fill(*templ, cv::RNG::UNIFORM, -1.0, 1.0);
}

using Correlation = void (*)(const cv::Mat& image, const cv::Mat& templ, cv::Mat* result);

void OpenCvCorrelation(const cv::Mat& image, const cv::Mat& templ, cv::Mat* result) {
  cv::matchTemplate(image, templ, *result, cv::TM_CCOEFF_NORMED);
}

void BM_TemplateCorrelation(benchmark::State& state, Correlation correlate) {
  cv::Mat image, templ, result;
  CorrelationInputs(state, &image, &templ);
  for (auto _ : state) {
    correlate(image, templ, &result);
    benchmark::DoNotOptimize(result.data);
  }
}
BENCHMARK_CAPTURE(BM_TemplateCorrelation, OpenCv, &OpenCvCorrelation)
    ->Args({21, 12})
    ->Args({41, 8})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_TemplateCorrelation, Direct,
                  static_cast<Correlation>(&CorrelationCoefficientNormed))
    ->Args({21, 12})
    ->Args({41, 8})
    ->Unit(benchmark::kMicrosecond);

// The matcher's searches of the query: the image prepared once (CorrelationImage), each call a
// window of it.
void BM_TemplateCorrelationPrepared(benchmark::State& state) {
  cv::Mat image, templ, result;
  CorrelationInputs(state, &image, &templ);
  const CorrelationImage prepared(image);
  for (auto _ : state) {
    CorrelationCoefficientNormed(prepared, cv::Rect(0, 0, image.cols, image.rows), templ, &result);
    benchmark::DoNotOptimize(result.data);
  }
}
BENCHMARK(BM_TemplateCorrelationPrepared)
    ->Args({21, 12})
    ->Args({41, 8})
    ->Unit(benchmark::kMicrosecond);

// One dense finishing round as the localizer runs it (full resolution, 14 px cells, 12 px window)
// on a real KITTI frame rendered at its true pose: the render's features, keypoints and
// correlations. Skips when ../shared is absent.
void BM_DenseMatchKitti(benchmark::State& state) {
  const std::string dataset = std::string(CAMRELOC_SHARED_DIR) + "/data/real/kitti_object_kuixu3";
  if (!std::filesystem::exists(dataset)) {
    state.SkipWithError(("no " + dataset).c_str());
    return;
  }
  const Frame frame = LoadFrames(dataset).front();
  const auto cloud = std::make_shared<PointCloud>(ReadScan(frame.scan_path, frame.scan_options));
  const cv::Mat query = cv::imread(frame.image_path, cv::IMREAD_GRAYSCALE);
  RenderOptions render;
  render.surface_spacing_m = 0.05;
  const RenderedView view = Render(render, frame.camera, frame.cam_from_lidar, {cloud});
  const DenseMatcher matcher{DenseMatcherOptions{}};
  const auto prepared = matcher.Prepare(query);
  MatchRequest request;
  request.search_radius_px = 12.0;
  request.keypoint_spacing = 0.7;
  std::size_t matches = 0;
  for (auto _ : state) matches = matcher.FindMatchesPrepared(view, *prepared, request).size();
  state.counters["matches"] = static_cast<double>(matches);
}
BENCHMARK(BM_DenseMatchKitti)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace camreloc

// The allocator set up as in camreloc (apps/process_setup.h): the figures are the product's.
int main(int argc, char** argv) {
  camreloc::cli::KeepFreedMemory();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
