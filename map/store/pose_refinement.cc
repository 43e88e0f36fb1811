#include "map/store/pose_refinement.h"

#include <pcl/filters/voxel_grid.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/gicp.h>

#include <cmath>
#include <cstdio>
#include <deque>
#include <stdexcept>
#include <unordered_map>

#include "map/store/posed_scans.h"

namespace camreloc {
namespace {

using Cloud = pcl::PointCloud<pcl::PointXYZ>;

// The scan's points within the range band, one per voxel.
Cloud::Ptr Thinned(const PointCloud& scan, const PoseRefinementOptions& o) {
  Cloud::Ptr band(new Cloud);
  band->reserve(scan.size());
  for (const Eigen::Vector3f& p : scan.points) {
    const float r = p.norm();
    if (std::isfinite(r) && r >= o.min_range_m && r <= o.max_range_m)
      band->push_back(pcl::PointXYZ(p.x(), p.y(), p.z()));
  }
  Cloud::Ptr thin(new Cloud);
  pcl::VoxelGrid<pcl::PointXYZ> grid;
  grid.setInputCloud(band);
  const float leaf = static_cast<float>(o.voxel_size_m);
  grid.setLeafSize(leaf, leaf, leaf);
  grid.filter(*thin);
  return thin;
}

std::string Num(double x) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.3g", x);
  return buf;
}

}  // namespace

void PoseRefinementOptions::Check() const {
  const auto positive = [](double v, const char* name) {
    if (!(v > 0.0) || !std::isfinite(v))
      throw std::invalid_argument(std::string("PoseRefinementOptions.") + name + " must be > 0");
  };
  positive(voxel_size_m, "voxel_size_m");
  positive(max_range_m, "max_range_m");
  positive(max_correspondence_m, "max_correspondence_m");
  positive(max_change_deg, "max_change_deg");
  positive(max_change_m, "max_change_m");
  positive(max_fitness_m2, "max_fitness_m2");
  if (!(min_range_m >= 0.0) || !(min_range_m < max_range_m))
    throw std::invalid_argument("PoseRefinementOptions.min_range_m must be in [0, max_range_m)");
  if (max_iterations < 1)
    throw std::invalid_argument("PoseRefinementOptions.max_iterations must be >= 1");
  if (local_map_scans < 1)
    throw std::invalid_argument("PoseRefinementOptions.local_map_scans must be >= 1");
}

PoseRefinementResult RefineScanPoses(const PoseRefinementOptions& options, const ScanSource& scans,
                                     const PoseRefinementProgress& progress) {
  options.Check();
  if (scans.size == 0) throw std::invalid_argument("RefineScanPoses: no scans");
  PoseRefinementResult out;
  std::deque<Cloud::Ptr> recent;  // thinned clouds of the last local_map_scans scans
  Eigen::Isometry3d previous_given = Eigen::Isometry3d::Identity();
  for (std::size_t k = 0; k < scans.size; ++k) {
    Eigen::Isometry3d given;
    const PointCloud scan = scans.load(k, &given);
    if (!given.matrix().allFinite())
      throw std::invalid_argument("RefineScanPoses: scan " + std::to_string(k) +
                                  " has a non-finite pose");
    Cloud::Ptr current = Thinned(scan, options);
    ScanPoseStep step;
    if (k == 0) {
      out.map_from_lidar.push_back(given);
    } else {
      const Eigen::Isometry3d given_motion = previous_given.inverse() * given;
      Eigen::Isometry3d motion = given_motion;
      // The recent scans in the frame of the previous one, at their refined poses.
      Cloud::Ptr target(new Cloud);
      const std::size_t n = recent.size();
      const Eigen::Isometry3d previous_from_map = out.map_from_lidar[k - 1].inverse();
      for (std::size_t i = 0; i < n; ++i) {
        const Eigen::Isometry3d previous_from_scan =
            previous_from_map * out.map_from_lidar[k - n + i];
        for (const pcl::PointXYZ& p : *recent[i]) {
          const Eigen::Vector3f q =
              (previous_from_scan * p.getVector3fMap().cast<double>()).cast<float>();
          target->push_back(pcl::PointXYZ(q.x(), q.y(), q.z()));
        }
      }
      if (current->size() < 100 || target->size() < 100) {
        step.reason = "too few points to register";
      } else {
        pcl::GeneralizedIterativeClosestPoint<pcl::PointXYZ, pcl::PointXYZ> gicp;
        gicp.setInputSource(current);
        gicp.setInputTarget(target);
        gicp.setMaxCorrespondenceDistance(options.max_correspondence_m);
        gicp.setMaximumIterations(options.max_iterations);
        Cloud aligned;
        gicp.align(aligned, given_motion.matrix().cast<float>());
        Eigen::Isometry3d registered(gicp.getFinalTransformation().cast<double>());
        registered.linear() =
            Eigen::Quaterniond(registered.rotation()).normalized().toRotationMatrix();
        const Eigen::Isometry3d change = given_motion.inverse() * registered;
        step.change_deg = Eigen::AngleAxisd(change.rotation()).angle() * 180.0 / M_PI;
        step.change_m = change.translation().norm();
        step.fitness_m2 = gicp.getFitnessScore(options.max_correspondence_m);
        if (!gicp.hasConverged()) {
          step.reason = "registration did not converge";
        } else if (!registered.matrix().allFinite()) {
          step.reason = "registration gave a non-finite pose";
        } else if (step.change_deg > options.max_change_deg ||
                   step.change_m > options.max_change_m) {
          step.reason = "registration moved the relative motion " + Num(step.change_deg) +
                        " deg / " + Num(step.change_m) + " m from the given one";
        } else if (!(step.fitness_m2 <= options.max_fitness_m2)) {
          step.reason =
              "registration fit is poor (mean squared distance " + Num(step.fitness_m2) + " m^2)";
        } else {
          step.registered = true;
          motion = registered;
          ++out.registered;
        }
      }
      out.map_from_lidar.push_back(out.map_from_lidar.back() * motion);
    }
    out.steps.push_back(step);
    recent.push_back(current);
    if (static_cast<int>(recent.size()) > options.local_map_scans) recent.pop_front();
    previous_given = given;
    if (progress) progress(k + 1, scans.size);
  }
  return out;
}

std::vector<Frame> RefineFramePoses(const PoseRefinementOptions& options,
                                    const std::vector<Frame>& frames, PoseRefinementResult* result,
                                    const PoseRefinementProgress& progress) {
  // PosedScansFromFrames: one scan per distinct file, in order of first appearance.
  std::unordered_map<std::string, std::size_t> scan_index;
  std::vector<std::string> first_ids;
  for (const Frame& f : frames) {
    if (scan_index.emplace(f.scan_path, first_ids.size()).second) first_ids.push_back(f.id);
  }
  PoseRefinementResult refined = RefineScanPoses(options, PosedScansFromFrames(frames), progress);
  refined.frame_ids = std::move(first_ids);
  std::vector<Frame> out = frames;
  for (Frame& f : out) f.map_from_lidar = refined.map_from_lidar.at(scan_index.at(f.scan_path));
  if (result) *result = std::move(refined);
  return out;
}

}  // namespace camreloc
