#include "localize/eval/pose_perturbation.h"

#include <cmath>
#include <stdexcept>

namespace camreloc {
namespace {

constexpr double kDegToRad = M_PI / 180.0;

double Uniform(double lo, double hi, std::mt19937_64* rng) {
  return std::uniform_real_distribution<double>(lo, hi)(*rng);
}

// Two unit vectors spanning the ground plane orthogonal to `up`.
void GroundBasis(const Eigen::Vector3d& up, Eigen::Vector3d* e1, Eigen::Vector3d* e2) {
  const Eigen::Vector3d helper =
      std::abs(up.x()) < 0.9 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitY();
  *e1 = up.cross(helper).normalized();
  *e2 = up.cross(*e1);
}

// map_from_cam' = delta * map_from_cam, delta rotating about the camera centre (axes of the map
// frame) and then shifting it.
Eigen::Isometry3d MovedPrior(const Eigen::Isometry3d& cam_from_map, const Eigen::Matrix3d& rotation,
                             const Eigen::Vector3d& shift) {
  const Eigen::Isometry3d map_from_cam = cam_from_map.inverse();
  Eigen::Isometry3d prior_map_from_cam = Eigen::Isometry3d::Identity();
  prior_map_from_cam.linear() = rotation * map_from_cam.linear();
  prior_map_from_cam.translation() = map_from_cam.translation() + shift;
  return prior_map_from_cam.inverse();
}

}  // namespace

PerturbationProtocol PerturbationProtocolFromString(const std::string& name) {
  if (name == "paper") return PerturbationProtocol::kPaper;
  if (name == "cmrnet") return PerturbationProtocol::kCmrNet;
  throw std::invalid_argument("unknown protocol '" + name + "' (expected paper or cmrnet)");
}

void PerturbationOptions::Check() const {
  auto non_negative = [](double v, const char* field) {
    if (!(v >= 0.0) || !std::isfinite(v)) {
      throw std::invalid_argument(std::string("PerturbationOptions.") + field +
                                  " must be finite and >= 0");
    }
  };
  non_negative(max_yaw_deg, "max_yaw_deg");
  non_negative(translation_m, "translation_m");
  non_negative(max_xy_m, "max_xy_m");
  non_negative(max_z_m, "max_z_m");
  non_negative(max_roll_pitch_deg, "max_roll_pitch_deg");
  if (!(up_in_map.norm() > 0.5))
    throw std::invalid_argument("PerturbationOptions.up_in_map must be a unit vector");
}

void PriorSigmasOfProtocol(const PerturbationOptions& options, double* tilt_sigma_deg,
                           double* height_sigma_m) {
  options.Check();
  if (options.protocol == PerturbationProtocol::kPaper) {
    *tilt_sigma_deg = kVehicleTiltSigmaDeg;
    *height_sigma_m = kVehicleHeightSigmaM;
    return;
  }
  // cmrnet moves tilt and height as far as yaw and position: the prior knows nothing the
  // estimate could lean on (measured: its offsets' standard deviations as sigmas, 5.8 deg /
  // 0.58 m, only reshuffled which map-mode queries succeed), so none is given.
  *tilt_sigma_deg = 0.0;
  *height_sigma_m = 0.0;
}

std::vector<double> TiltOffsetsOfProtocol(const PerturbationOptions& options) {
  options.Check();
  if (options.protocol == PerturbationProtocol::kPaper) return {};
  return {-6.0, 6.0};
}

std::vector<double> LateralOffsetsOfProtocol(const PerturbationOptions& options) {
  options.Check();
  if (options.protocol == PerturbationProtocol::kPaper || options.max_xy_m <= 1.0) return {0.0};
  return {-1.0, 0.0, 1.0};
}

Eigen::Isometry3d SamplePrior(const PerturbationOptions& options,
                              const Eigen::Isometry3d& cam_from_map, std::mt19937_64* rng) {
  options.Check();
  const Eigen::Vector3d up = options.up_in_map.normalized();
  Eigen::Vector3d e1, e2;
  GroundBasis(up, &e1, &e2);
  Eigen::Matrix3d rotation;
  Eigen::Vector3d shift;
  if (options.protocol == PerturbationProtocol::kPaper) {
    rotation =
        Eigen::AngleAxisd(Uniform(-options.max_yaw_deg, options.max_yaw_deg, rng) * kDegToRad, up)
            .toRotationMatrix();
    const double heading = Uniform(-M_PI, M_PI, rng);
    shift = options.translation_m * (std::cos(heading) * e1 + std::sin(heading) * e2);
  } else {
    const double rp = options.max_roll_pitch_deg * kDegToRad;
    const double yaw = options.max_yaw_deg * kDegToRad;
    rotation = (Eigen::AngleAxisd(Uniform(-yaw, yaw, rng), up) *
                Eigen::AngleAxisd(Uniform(-rp, rp, rng), e2) *
                Eigen::AngleAxisd(Uniform(-rp, rp, rng), e1))
                   .toRotationMatrix();
    shift = Uniform(-options.max_xy_m, options.max_xy_m, rng) * e1 +
            Uniform(-options.max_xy_m, options.max_xy_m, rng) * e2 +
            Uniform(-options.max_z_m, options.max_z_m, rng) * up;
  }
  return MovedPrior(cam_from_map, rotation, shift);
}

Eigen::Isometry3d OffsetPrior(const Eigen::Isometry3d& cam_from_map, double yaw_deg, double right_m,
                              const Eigen::Vector3d& up_in_map) {
  if (!std::isfinite(yaw_deg) || !std::isfinite(right_m))
    throw std::invalid_argument("OffsetPrior: yaw_deg and right_m must be finite");
  const Eigen::Vector3d up = up_in_map.normalized();
  // The camera's right axis (its x) in the map, projected on the ground plane.
  const Eigen::Vector3d right_in_map = cam_from_map.linear().transpose().col(0);
  const Eigen::Vector3d ground_right = right_in_map - right_in_map.dot(up) * up;
  if (ground_right.norm() < 1e-6)
    throw std::invalid_argument("OffsetPrior: the camera's right axis is vertical");
  const Eigen::Matrix3d rotation = Eigen::AngleAxisd(yaw_deg * kDegToRad, up).toRotationMatrix();
  return MovedPrior(cam_from_map, rotation, right_m * ground_right.normalized());
}

}  // namespace camreloc
