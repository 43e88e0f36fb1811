#include "localize/pnp.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <stdexcept>

namespace camreloc {
namespace {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d s;
  s << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return s;
}

// Pixels of a distorted camera mapped to the ideal pinhole camera with the same K.
std::vector<cv::Point2d> IdealPixels(const Camera& camera, const std::vector<Eigen::Vector2d>& uv) {
  std::vector<cv::Point2d> out;
  out.reserve(uv.size());
  for (const auto& p : uv) {
    const Eigen::Vector2d xy = camera.Undistort(p);
    out.emplace_back(camera.fx * xy.x() + camera.cx, camera.fy * xy.y() + camera.cy);
  }
  return out;
}

Eigen::Isometry3d FromRvecTvec(const cv::Mat& rvec, const cv::Mat& tvec) {
  cv::Mat R;
  cv::Rodrigues(rvec, R);
  Eigen::Matrix3d Re;
  Eigen::Vector3d te;
  cv::cv2eigen(R, Re);
  cv::cv2eigen(tvec, te);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Re;
  T.translation() = te;
  return T;
}

struct Residuals {
  double cost = 0.0;  // robust
  double sum_sq = 0.0;
  int count = 0;
};

// Robust (Huber) normal equations of the ideal-pixel reprojection error at pose T.
Residuals Linearize(const PnpOptions& options, const Camera& camera,
                    const std::vector<cv::Point2d>& ideal,
                    const std::vector<Eigen::Vector3d>& p_in_map, const Eigen::Isometry3d& T,
                    Matrix6d* H, Vector6d* g) {
  Residuals r;
  if (H) H->setZero();
  if (g) g->setZero();
  for (std::size_t i = 0; i < ideal.size(); ++i) {
    const Eigen::Vector3d pc = T * p_in_map[i];
    if (pc.z() <= 1e-6) {
      r.cost += 1e6;
      continue;
    }
    const double inv_z = 1.0 / pc.z();
    const Eigen::Vector2d e(camera.fx * pc.x() * inv_z + camera.cx - ideal[i].x,
                            camera.fy * pc.y() * inv_z + camera.cy - ideal[i].y);
    const double n = e.norm();
    const double w = n <= options.huber_px ? 1.0 : options.huber_px / n;
    r.cost += n <= options.huber_px ? 0.5 * n * n : options.huber_px * (n - 0.5 * options.huber_px);
    r.sum_sq += n * n;
    ++r.count;
    if (!H) continue;
    Eigen::Matrix<double, 2, 3> dproj;
    dproj << camera.fx * inv_z, 0, -camera.fx * pc.x() * inv_z * inv_z, 0, camera.fy * inv_z,
        -camera.fy * pc.y() * inv_z * inv_z;
    Eigen::Matrix<double, 3, 6> dp;
    dp << Eigen::Matrix3d::Identity(), -Skew(pc);
    const Eigen::Matrix<double, 2, 6> J = dproj * dp;
    *H += w * J.transpose() * J;
    *g += w * J.transpose() * e;
  }
  return r;
}

}  // namespace

void PnpOptions::Check() const {
  if (!(ransac_reproj_error_px > 0.0))
    throw std::invalid_argument("PnpOptions.ransac_reproj_error_px must be > 0");
  if (ransac_iterations < 1)
    throw std::invalid_argument("PnpOptions.ransac_iterations must be >= 1");
  if (!(ransac_confidence > 0.0 && ransac_confidence < 1.0)) {
    throw std::invalid_argument("PnpOptions.ransac_confidence must be in (0, 1)");
  }
  if (min_inliers < 4) throw std::invalid_argument("PnpOptions.min_inliers must be >= 4");
  if (!(min_inlier_ratio >= 0.0 && min_inlier_ratio <= 1.0)) {
    throw std::invalid_argument("PnpOptions.min_inlier_ratio must be in [0, 1]");
  }
  if (refine_iterations < 0)
    throw std::invalid_argument("PnpOptions.refine_iterations must be >= 0");
  if (!(huber_px > 0.0)) throw std::invalid_argument("PnpOptions.huber_px must be > 0");
}

Eigen::Isometry3d ExpSE3(const Vector6d& delta) {
  const Eigen::Vector3d v = delta.head<3>(), w = delta.tail<3>();
  const double theta = w.norm();
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity(), V = Eigen::Matrix3d::Identity();
  if (theta > 1e-12) {
    const Eigen::Matrix3d W = Skew(w / theta);
    R = Eigen::AngleAxisd(theta, w / theta).toRotationMatrix();
    V += (1 - std::cos(theta)) / theta * W + (theta - std::sin(theta)) / theta * W * W;
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = V * v;
  return T;
}

void RefinePose(const PnpOptions& options, const Camera& camera,
                const std::vector<Eigen::Vector2d>& uv,
                const std::vector<Eigen::Vector3d>& p_in_map, const Eigen::Isometry3d& initial,
                PnpResult* result) {
  const std::vector<cv::Point2d> ideal = IdealPixels(camera, uv);
  Eigen::Isometry3d T = initial;
  double lambda = 1e-3;
  Matrix6d H;
  Vector6d g;
  Residuals current = Linearize(options, camera, ideal, p_in_map, T, &H, &g);
  for (int it = 0; it < options.refine_iterations; ++it) {
    Matrix6d A = H;
    A.diagonal() *= 1.0 + lambda;
    const Vector6d delta = -A.ldlt().solve(g);
    if (!delta.allFinite()) break;
    const Eigen::Isometry3d candidate = ExpSE3(delta) * T;
    const Residuals next = Linearize(options, camera, ideal, p_in_map, candidate, nullptr, nullptr);
    if (next.cost < current.cost) {
      T = candidate;
      lambda = std::max(lambda * 0.3, 1e-9);
      current = Linearize(options, camera, ideal, p_in_map, T, &H, &g);
      if (delta.norm() < 1e-10) break;
    } else {
      lambda *= 10.0;
      if (lambda > 1e8) break;
    }
  }
  result->cam_from_map = T;
  result->rms_reproj_error_px = current.count > 0 ? std::sqrt(current.sum_sq / current.count) : 0.0;
  const int dof = std::max(1, 2 * current.count - 6);
  const double sigma2 = current.sum_sq / dof;
  Eigen::FullPivLU<Matrix6d> lu(H);
  result->covariance =
      lu.isInvertible() ? Matrix6d(sigma2 * lu.inverse()) : Matrix6d::Constant(INFINITY);
}

PnpResult EstimatePose(const PnpOptions& options, const Camera& camera,
                       const std::vector<Eigen::Vector2d>& uv,
                       const std::vector<Eigen::Vector3d>& p_in_map) {
  options.Check();
  if (uv.size() != p_in_map.size()) {
    throw std::invalid_argument("EstimatePose: " + std::to_string(uv.size()) + " pixels but " +
                                std::to_string(p_in_map.size()) + " points");
  }
  for (std::size_t i = 0; i < uv.size(); ++i) {
    if (!uv[i].allFinite() || !p_in_map[i].allFinite()) {
      throw std::invalid_argument("EstimatePose: non-finite correspondence " + std::to_string(i));
    }
  }
  PnpResult result;
  result.inlier_mask.assign(uv.size(), 0);
  if (static_cast<int>(uv.size()) < options.min_inliers) {
    result.failure_reason = "too few matches (" + std::to_string(uv.size()) + " < " +
                            std::to_string(options.min_inliers) + ")";
    return result;
  }
  const std::vector<cv::Point2d> ideal = IdealPixels(camera, uv);
  std::vector<cv::Point3d> object;
  object.reserve(p_in_map.size());
  for (const auto& p : p_in_map) object.emplace_back(p.x(), p.y(), p.z());
  cv::Mat K;
  cv::eigen2cv(camera.K(), K);
  cv::Mat rvec, tvec;
  std::vector<int> inliers;
  const bool ok = cv::solvePnPRansac(object, ideal, K, cv::noArray(), rvec, tvec, false,
                                     options.ransac_iterations, options.ransac_reproj_error_px,
                                     options.ransac_confidence, inliers, cv::SOLVEPNP_EPNP);
  if (!ok || static_cast<int>(inliers.size()) < options.min_inliers) {
    result.failure_reason = "too few inliers (" + std::to_string(inliers.size()) + " of " +
                            std::to_string(uv.size()) + " matches)";
    return result;
  }
  // Refine on the RANSAC inliers, then re-select inliers at the refined pose and refine again.
  Eigen::Isometry3d T = FromRvecTvec(rvec, tvec);
  for (int round = 0; round < 2; ++round) {
    std::vector<Eigen::Vector2d> in_uv;
    std::vector<Eigen::Vector3d> in_p;
    if (round == 0) {
      for (int i : inliers) {
        in_uv.push_back(uv[i]);
        in_p.push_back(p_in_map[i]);
      }
    } else {
      for (std::size_t i = 0; i < uv.size(); ++i) {
        if (!result.inlier_mask[i]) continue;
        in_uv.push_back(uv[i]);
        in_p.push_back(p_in_map[i]);
      }
    }
    if (static_cast<int>(in_uv.size()) < options.min_inliers) break;
    RefinePose(options, camera, in_uv, in_p, T, &result);
    T = result.cam_from_map;
    result.num_inliers = 0;
    for (std::size_t i = 0; i < uv.size(); ++i) {
      const Eigen::Vector3d pc = T * p_in_map[i];
      Eigen::Vector2d proj;
      const bool in =
          camera.Project(pc, &proj) && (proj - uv[i]).norm() <= options.ransac_reproj_error_px;
      result.inlier_mask[i] = in;
      result.num_inliers += in;
    }
  }
  const double ratio = static_cast<double>(result.num_inliers) / uv.size();
  if (result.num_inliers < options.min_inliers) {
    result.failure_reason =
        "too few inliers after refinement (" + std::to_string(result.num_inliers) + ")";
  } else if (ratio < options.min_inlier_ratio) {
    result.failure_reason = "inlier ratio too low (" + std::to_string(ratio) + ")";
  } else if (!result.covariance.allFinite()) {
    result.failure_reason = "degenerate geometry (singular refinement)";
  } else {
    result.success = true;
  }
  return result;
}

}  // namespace camreloc
