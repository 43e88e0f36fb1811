// camreloc render: intensity.png, depth.png and overlay.png of a virtual view.
#include <algorithm>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>

#include "apps/cli_common.h"
#include "map/render/frame_view.h"
#include "map/rigid_transform.h"

namespace camreloc::cli {
namespace {

struct RenderArgs {
  std::string dataset, frame_id, map_dir, out;
  std::vector<double> cam_from_map;  // 16 numbers, row-major
  RenderOptions options;
};

const Frame& SelectFrame(const std::vector<Frame>& frames, const std::string& id,
                         const std::string& dataset) {
  if (frames.empty()) throw std::runtime_error(dataset + ": no frames");
  if (id.empty()) return frames.front();
  const auto it =
      std::find_if(frames.begin(), frames.end(), [&](const Frame& f) { return f.id == id; });
  if (it == frames.end()) throw std::runtime_error(dataset + ": no frame with id '" + id + "'");
  return *it;
}

std::optional<Eigen::Isometry3d> PoseFromArgs(const std::vector<double>& m) {
  if (m.empty()) return std::nullopt;
  return RigidFromRowMajor(m, "--cam-from-map");
}

void Run(const RenderArgs& args) {
  Warnings warnings;
  const std::vector<Frame> frames = LoadFrames(args.dataset, warnings.Sink());
  const Frame& frame = SelectFrame(frames, args.frame_id, args.dataset);
  const cv::Mat image = cv::imread(frame.image_path, cv::IMREAD_COLOR);
  if (image.empty()) throw std::runtime_error(frame.image_path + ": cannot read image");
  if (image.cols != frame.camera.width || image.rows != frame.camera.height) {
    throw std::runtime_error(frame.image_path + ": image is " + std::to_string(image.cols) + "x" +
                             std::to_string(image.rows) + " but the camera of frame '" + frame.id +
                             "' is " + std::to_string(frame.camera.width) + "x" +
                             std::to_string(frame.camera.height));
  }
  std::unique_ptr<TiledMap> map;
  if (!args.map_dir.empty()) map = std::make_unique<TiledMap>(args.map_dir);
  const RenderedView view =
      RenderFrame(args.options, frame, map.get(), PoseFromArgs(args.cam_from_map));
  std::filesystem::create_directories(args.out);
  WritePng(args.out + "/intensity.png", view.Intensity8U());
  WritePng(args.out + "/depth.png", ColorizeDepth(view.depth, args.options.max_depth_m));
  WritePng(args.out + "/overlay.png",
           DrawOverlay(view, image, std::min(args.options.max_depth_m, 60.0)));
  const int measured = cv::countNonZero(view.index >= 0);
  WriteJson({{"frame", frame.id},
             {"image", frame.image_path},
             {"width", frame.camera.width},
             {"height", frame.camera.height},
             {"points_in_view", view.num_points_in_view},
             {"measured_pixel_fraction", double(measured) / (view.index.rows * view.index.cols)},
             {"outputs",
              {args.out + "/intensity.png", args.out + "/depth.png", args.out + "/overlay.png"}},
             {"warnings", warnings.Json()}},
            "");
}

}  // namespace

void AddRenderCommand(CLI::App& app, const GlobalOptions& global) {
  auto args = std::make_shared<RenderArgs>();
  CLI::App* cmd = app.add_subcommand(
      "render",
      "Render the intensity/depth view a frame's camera sees of a map or of its own scan");
  cmd->add_option("--dataset", args->dataset, "Dataset (any layout LoadFrames reads)")->required();
  cmd->add_option("--frame", args->frame_id, "Frame id (default: the first frame)");
  cmd->add_option("--map", args->map_dir, "Tiled map directory (default: the frame's own scan)");
  cmd->add_option("--cam-from-map", args->cam_from_map,
                  "Camera pose, 16 numbers row-major (default: the frame's true pose)")
      ->expected(16)
      ->delimiter(',');
  cmd->add_option("--out", args->out, "Output directory")->required();
  cmd->add_option("--max-depth", args->options.max_depth_m, "Far clip (m)")->capture_default_str();
  cmd->add_option("--surface-spacing", args->options.surface_spacing_m,
                  "Point spacing that splats close up (m)")
      ->capture_default_str();
  cmd->add_option("--max-splat", args->options.max_splat_radius_px, "Largest splat half-size (px)")
      ->capture_default_str();
  cmd->callback([args] {
    args->options.fill_holes = false;  // pictures show measured pixels only
    Run(*args);
  });
}

}  // namespace camreloc::cli
