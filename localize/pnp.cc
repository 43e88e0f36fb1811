#include "localize/pnp.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <random>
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
  // The prior's terms (PnpPosePrior): residuals in sigmas, weighted as huber_px pixels each.
  const PnpPosePrior& prior = options.prior;
  const Eigen::Vector3d up_c = T.linear() * prior.up_in_map;
  if (prior.tilt_sigma_deg > 0.0) {
    // Left perturbation: R' up = R up + w x (R up), so d(R up)/dw = -[R up]x.
    const double k = std::pow(options.huber_px / (prior.tilt_sigma_deg * M_PI / 180.0), 2);
    const Eigen::Vector3d e = up_c - prior.up_in_camera;
    r.cost += 0.5 * k * e.squaredNorm();
    if (H) {
      Eigen::Matrix<double, 3, 6> J = Eigen::Matrix<double, 3, 6>::Zero();
      J.rightCols<3>() = -Skew(up_c);
      *H += k * J.transpose() * J;
      *g += k * J.transpose() * e;
    }
  }
  if (prior.height_sigma_m > 0.0) {
    // Camera centre c = -R^T t; with the left perturbation c' = c - R^T v to first order.
    const double k = std::pow(options.huber_px / prior.height_sigma_m, 2);
    const Eigen::Vector3d center = -(T.linear().transpose() * T.translation());
    const double e = prior.up_in_map.dot(center) - prior.height_m;
    r.cost += 0.5 * k * e * e;
    if (H) {
      Vector6d J = Vector6d::Zero();
      J.head<3>() = -up_c;
      *H += k * J * J.transpose();
      *g += k * J * e;
    }
  }
  return r;
}

// RANSAC over the poses that keep the prior's tilt (the map's up axis seen where the prior sees
// it): a turn about the up axis and a translation, 4 degrees of freedom. With R = R0 Rot(up, theta)
// (R0 any rotation taking up_in_map to up_in_camera), a point X lands at
// a + cos(theta) b + sin(theta) d + t (a, b, d: R0 applied to X's parts along, across and about
// the up axis), so each correspondence gives two equations linear in (cos, sin, t): 3 of them
// make a hypothesis. Fills the best pose and its inliers at ransac_reproj_error_px; false when
// none has min_inliers.
bool UprightRansac(const PnpOptions& options, const Camera& camera,
                   const std::vector<cv::Point2d>& ideal,
                   const std::vector<Eigen::Vector3d>& p_in_map, Eigen::Isometry3d* best_pose,
                   std::vector<int>* best_inliers) {
  const Eigen::Vector3d up = options.prior.up_in_map;
  const Eigen::Matrix3d R0 =
      Eigen::Quaterniond::FromTwoVectors(up, options.prior.up_in_camera).toRotationMatrix();
  const int n = static_cast<int>(ideal.size());
  std::vector<Eigen::Vector3d> a(n), b(n), d(n);
  std::vector<Eigen::Vector2d> ray(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d& X = p_in_map[i];
    const Eigen::Vector3d along = up.dot(X) * up;
    a[i] = R0 * along;
    b[i] = R0 * (X - along);
    d[i] = R0 * up.cross(X);
    ray[i] =
        Eigen::Vector2d((ideal[i].x - camera.cx) / camera.fx, (ideal[i].y - camera.cy) / camera.fy);
  }
  // The pose of a sample (or of any index set): (cos, sin, t) by least squares, then t again with
  // the turn normalized.
  const auto solve = [&](const int* idx, int m, Eigen::Isometry3d* pose) {
    Eigen::MatrixXd A(2 * m, 5);
    Eigen::VectorXd rhs(2 * m);
    for (int k = 0; k < m; ++k) {
      const int i = idx[k];
      const double u = ray[i].x(), v = ray[i].y();
      A.row(2 * k) << u * b[i].z() - b[i].x(), u * d[i].z() - d[i].x(), -1.0, 0.0, u;
      A.row(2 * k + 1) << v * b[i].z() - b[i].y(), v * d[i].z() - d[i].y(), 0.0, -1.0, v;
      rhs(2 * k) = -(u * a[i].z() - a[i].x());
      rhs(2 * k + 1) = -(v * a[i].z() - a[i].y());
    }
    const Eigen::VectorXd x = A.colPivHouseholderQr().solve(rhs);
    if (!x.allFinite() || std::hypot(x(0), x(1)) < 0.2) return false;
    const double theta = std::atan2(x(1), x(0));
    const Eigen::Matrix3d R = R0 * Eigen::AngleAxisd(theta, up).toRotationMatrix();
    Eigen::MatrixXd At(2 * m, 3);
    Eigen::VectorXd rt(2 * m);
    for (int k = 0; k < m; ++k) {
      const int i = idx[k];
      const double u = ray[i].x(), v = ray[i].y();
      const Eigen::Vector3d P = R * p_in_map[i];
      At.row(2 * k) << -1.0, 0.0, u;
      At.row(2 * k + 1) << 0.0, -1.0, v;
      rt(2 * k) = -(u * P.z() - P.x());
      rt(2 * k + 1) = -(v * P.z() - P.y());
    }
    const Eigen::Vector3d t = At.colPivHouseholderQr().solve(rt);
    if (!t.allFinite()) return false;
    pose->linear() = R;
    pose->translation() = t;
    return true;
  };
  const auto inliers_of = [&](const Eigen::Isometry3d& pose, std::vector<int>* out) {
    out->clear();
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector3d pc = pose * p_in_map[i];
      if (pc.z() <= 1e-6) continue;
      const double ex = camera.fx * pc.x() / pc.z() + camera.cx - ideal[i].x;
      const double ey = camera.fy * pc.y() / pc.z() + camera.cy - ideal[i].y;
      if (ex * ex + ey * ey <= options.ransac_reproj_error_px * options.ransac_reproj_error_px)
        out->push_back(i);
    }
  };
  std::mt19937 rng(0x5eedu + static_cast<unsigned>(n));
  std::uniform_int_distribution<int> pick(0, n - 1);
  best_inliers->clear();
  std::vector<int> inliers;
  double needed = options.ransac_iterations;
  for (int it = 0; it < options.ransac_iterations && it < needed; ++it) {
    int idx[3] = {pick(rng), pick(rng), pick(rng)};
    if (idx[0] == idx[1] || idx[0] == idx[2] || idx[1] == idx[2]) continue;
    Eigen::Isometry3d pose = Eigen::Isometry3d::Identity();
    if (!solve(idx, 3, &pose)) continue;
    inliers_of(pose, &inliers);
    if (inliers.size() <= best_inliers->size()) continue;
    // Re-fit on the consensus (linear, all inliers) before keeping it.
    Eigen::Isometry3d refit = pose;
    std::vector<int> refit_inliers;
    if (solve(inliers.data(), static_cast<int>(inliers.size()), &refit)) {
      inliers_of(refit, &refit_inliers);
      if (refit_inliers.size() >= inliers.size()) {
        pose = refit;
        inliers.swap(refit_inliers);
      }
    }
    *best_pose = pose;
    *best_inliers = inliers;
    const double w = static_cast<double>(inliers.size()) / n;
    const double miss = 1.0 - w * w * w;
    needed = miss <= 0.0
                 ? 0.0
                 : std::log(1.0 - options.ransac_confidence) / std::log(std::max(miss, 1e-12));
  }
  return static_cast<int>(best_inliers->size()) >= options.min_inliers;
}

}  // namespace

PnpPosePrior PnpPosePrior::Of(const Eigen::Isometry3d& prior_cam_from_map,
                              const Eigen::Vector3d& up_in_map, double tilt_sigma_deg,
                              double height_sigma_m) {
  PnpPosePrior p;
  p.up_in_map = up_in_map.normalized();
  p.up_in_camera = prior_cam_from_map.linear() * p.up_in_map;
  p.height_m = p.up_in_map.dot(prior_cam_from_map.inverse().translation());
  p.tilt_sigma_deg = tilt_sigma_deg;
  p.height_sigma_m = height_sigma_m;
  return p;
}

double PnpPosePrior::TiltDeg(const Eigen::Isometry3d& cam_from_map) const {
  const double c = std::clamp((cam_from_map.linear() * up_in_map).dot(up_in_camera), -1.0, 1.0);
  return std::acos(c) * 180.0 / M_PI;
}

double PnpPosePrior::HeightOffsetM(const Eigen::Isometry3d& cam_from_map) const {
  return up_in_map.dot(cam_from_map.inverse().translation()) - height_m;
}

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
  if (!(prior.tilt_sigma_deg >= 0.0) || !std::isfinite(prior.tilt_sigma_deg) ||
      !(prior.height_sigma_m >= 0.0) || !std::isfinite(prior.height_sigma_m)) {
    throw std::invalid_argument("PnpOptions.prior.*_sigma_* must be finite and >= 0 (0: off)");
  }
  if (prior.active() &&
      (!prior.up_in_map.allFinite() || std::abs(prior.up_in_map.norm() - 1.0) > 1e-6 ||
       !prior.up_in_camera.allFinite() || std::abs(prior.up_in_camera.norm() - 1.0) > 1e-6 ||
       !std::isfinite(prior.height_m))) {
    throw std::invalid_argument("PnpOptions.prior: up axes must be unit vectors, height finite");
  }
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
  std::vector<int> inliers;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  bool ok = false;
  if (options.prior.KnowsTilt()) {
    ok = UprightRansac(options, camera, ideal, p_in_map, &T, &inliers);
  }
  // No upright consensus (or no tilt prior): the general 6-DoF hypotheses; the refinement below
  // still weighs the prior.
  if (!ok) {
    std::vector<cv::Point3d> object;
    object.reserve(p_in_map.size());
    for (const auto& p : p_in_map) object.emplace_back(p.x(), p.y(), p.z());
    cv::Mat K;
    cv::eigen2cv(camera.K(), K);
    cv::Mat rvec, tvec;
    ok = cv::solvePnPRansac(object, ideal, K, cv::noArray(), rvec, tvec, false,
                            options.ransac_iterations, options.ransac_reproj_error_px,
                            options.ransac_confidence, inliers, cv::SOLVEPNP_EPNP);
    if (ok) T = FromRvecTvec(rvec, tvec);
  }
  if (!ok || static_cast<int>(inliers.size()) < options.min_inliers) {
    result.failure_reason = "too few inliers (" + std::to_string(inliers.size()) + " of " +
                            std::to_string(uv.size()) + " matches)";
    return result;
  }
  // Refine on the RANSAC inliers, then re-select inliers at the refined pose and refine again.
  const auto refine_consensus = [&](const PnpOptions& o, Eigen::Isometry3d T) {
    result.inlier_mask.assign(uv.size(), 0);
    for (const int i : inliers) result.inlier_mask[i] = 1;
    for (int round = 0; round < 2; ++round) {
      std::vector<Eigen::Vector2d> in_uv;
      std::vector<Eigen::Vector3d> in_p;
      for (std::size_t i = 0; i < uv.size(); ++i) {
        if (!result.inlier_mask[i]) continue;
        in_uv.push_back(uv[i]);
        in_p.push_back(p_in_map[i]);
      }
      if (static_cast<int>(in_uv.size()) < o.min_inliers) break;
      RefinePose(o, camera, in_uv, in_p, T, &result);
      T = result.cam_from_map;
      result.num_inliers = 0;
      for (std::size_t i = 0; i < uv.size(); ++i) {
        const Eigen::Vector3d pc = T * p_in_map[i];
        Eigen::Vector2d proj;
        const bool in =
            camera.Project(pc, &proj) && (proj - uv[i]).norm() <= o.ransac_reproj_error_px;
        result.inlier_mask[i] = in;
        result.num_inliers += in;
      }
    }
  };
  refine_consensus(options, T);
  // The prior pulled the consensus apart (too few inliers left): the matches alone decide.
  if (options.prior.active() && result.num_inliers < options.min_inliers) {
    PnpOptions free = options;
    free.prior = PnpPosePrior{};
    refine_consensus(free, T);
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
