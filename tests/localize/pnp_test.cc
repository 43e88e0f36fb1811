#include "localize/pnp.h"

#include <gtest/gtest.h>

#include <random>

#include "localize/eval/pose_perturbation.h"
#include "test_support.h"

namespace camreloc {
namespace {

Camera KittiLike() { return test::KittiCamera(); }

Eigen::Isometry3d TruePose() {
  Eigen::Isometry3d map_from_cam = Eigen::Isometry3d::Identity();
  map_from_cam.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitY()).toRotationMatrix();
  map_from_cam.translation() = Eigen::Vector3d(2.0, -0.5, 1.0);
  return map_from_cam.inverse();
}

// n correspondences seen by `camera` at `cam_from_map`, pixel noise sigma, a fraction replaced by
// random outliers.
void MakeCorrespondences(const Camera& camera, const Eigen::Isometry3d& cam_from_map, int n,
                         double noise_px, double outlier_fraction, std::mt19937_64* rng,
                         std::vector<Eigen::Vector2d>* uv, std::vector<Eigen::Vector3d>* p_in_map) {
  std::uniform_real_distribution<double> u(0, camera.width - 1), v(0, camera.height - 1), d(4, 40),
      unit(0, 1);
  std::normal_distribution<double> noise(0.0, noise_px);
  const Eigen::Isometry3d map_from_cam = cam_from_map.inverse();
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d px(u(*rng), v(*rng));
    const Eigen::Vector3d p_in_cam = camera.Unproject(px) * d(*rng);
    p_in_map->push_back(map_from_cam * p_in_cam);
    if (unit(*rng) < outlier_fraction) {
      uv->emplace_back(u(*rng), v(*rng));
    } else {
      Eigen::Vector2d obs;
      camera.Project(p_in_cam, &obs);
      uv->push_back(obs + Eigen::Vector2d(noise(*rng), noise(*rng)));
    }
  }
}

TEST(Pnp, RecoversPoseWithHalfOutliers) {
  std::mt19937_64 rng(11);
  std::vector<Eigen::Vector2d> uv;
  std::vector<Eigen::Vector3d> p;
  MakeCorrespondences(KittiLike(), TruePose(), 400, 0.5, 0.5, &rng, &uv, &p);
  const PnpResult r = EstimatePose(PnpOptions{}, KittiLike(), uv, p);
  ASSERT_TRUE(r.success) << r.failure_reason;
  const PoseError e = ComputePoseError(r.cam_from_map, TruePose());
  EXPECT_LT(e.rotation_deg, 0.05);
  EXPECT_LT(e.center_m, 0.03);
  EXPECT_GT(r.num_inliers, 170);
  EXPECT_LT(r.num_inliers, 240);
  EXPECT_LT(r.rms_reproj_error_px, 1.0);
}

TEST(Pnp, DistortedCamera) {
  Camera cam = KittiLike();
  cam.model = CameraModel::kRadTan;
  cam.dist = {-0.2, 0.05, 0.001, -0.001};
  std::mt19937_64 rng(12);
  std::vector<Eigen::Vector2d> uv;
  std::vector<Eigen::Vector3d> p;
  MakeCorrespondences(cam, TruePose(), 200, 0.3, 0.3, &rng, &uv, &p);
  const PnpResult r = EstimatePose(PnpOptions{}, cam, uv, p);
  ASSERT_TRUE(r.success) << r.failure_reason;
  EXPECT_LT(ComputePoseError(r.cam_from_map, TruePose()).rotation_deg, 0.05);
}

TEST(Pnp, CovarianceShrinksAsInliersGrow) {
  double previous_trace = INFINITY;
  for (int n : {30, 120, 480}) {
    std::mt19937_64 rng(13);
    std::vector<Eigen::Vector2d> uv;
    std::vector<Eigen::Vector3d> p;
    MakeCorrespondences(KittiLike(), TruePose(), n, 1.0, 0.0, &rng, &uv, &p);
    const PnpResult r = EstimatePose(PnpOptions{}, KittiLike(), uv, p);
    ASSERT_TRUE(r.success) << r.failure_reason;
    const double trace = r.covariance.trace();
    EXPECT_LT(trace, previous_trace * 0.6) << n << " inliers";
    previous_trace = trace;
  }
}

TEST(Pnp, CovarianceMatchesEmpiricalSpread) {
  // Over repeated noise draws, the spread of the estimate agrees with the predicted covariance.
  std::vector<double> rot_err;
  double predicted = 0.0;
  for (int trial = 0; trial < 40; ++trial) {
    std::mt19937_64 rng(100 + trial);
    std::vector<Eigen::Vector2d> uv;
    std::vector<Eigen::Vector3d> p;
    MakeCorrespondences(KittiLike(), TruePose(), 100, 1.0, 0.0, &rng, &uv, &p);
    PnpResult r;
    RefinePose(PnpOptions{}, KittiLike(), uv, p, TruePose(), &r);
    const Eigen::AngleAxisd aa(r.cam_from_map.linear() * TruePose().linear().transpose());
    rot_err.push_back(aa.angle() * aa.angle());
    predicted += r.covariance.bottomRightCorner<3, 3>().trace() / 40.0;
  }
  double empirical = 0.0;
  for (double e : rot_err) empirical += e / rot_err.size();
  EXPECT_GT(empirical / predicted, 0.5);
  EXPECT_LT(empirical / predicted, 2.0);
}

TEST(Pnp, FailsHonestlyOnNoise) {
  std::mt19937_64 rng(14);
  std::vector<Eigen::Vector2d> uv;
  std::vector<Eigen::Vector3d> p;
  MakeCorrespondences(KittiLike(), TruePose(), 300, 0.5, 1.0, &rng, &uv, &p);  // all outliers
  const PnpResult r = EstimatePose(PnpOptions{}, KittiLike(), uv, p);
  EXPECT_FALSE(r.success);
  EXPECT_FALSE(r.failure_reason.empty());
  const PnpResult few = EstimatePose(PnpOptions{}, KittiLike(), {uv.begin(), uv.begin() + 5},
                                     {p.begin(), p.begin() + 5});
  EXPECT_FALSE(few.success);
  EXPECT_NE(few.failure_reason.find("too few matches"), std::string::npos);
}

TEST(Pnp, RejectsMalformedInput) {
  EXPECT_THROW(EstimatePose(PnpOptions{}, KittiLike(), {Eigen::Vector2d(1, 2)}, {}),
               std::invalid_argument);
  EXPECT_THROW(EstimatePose(PnpOptions{}, KittiLike(), {Eigen::Vector2d(NAN, 2)},
                            {Eigen::Vector3d(1, 2, 3)}),
               std::invalid_argument);
  PnpOptions bad;
  bad.min_inliers = 2;
  EXPECT_THROW(bad.Check(), std::invalid_argument);
}

// Tilt and height errors of `estimate` against `truth` about the map's z axis.
void TiltHeightError(const Eigen::Isometry3d& estimate, const Eigen::Isometry3d& truth,
                     double* tilt_deg, double* height_m) {
  const PnpPosePrior at_truth = PnpPosePrior::Of(truth, Eigen::Vector3d::UnitZ(), 1.0, 1.0);
  *tilt_deg = at_truth.TiltDeg(estimate);
  *height_m = std::abs(at_truth.HeightOffsetM(estimate));
}

TEST(Pnp, TiltAndHeightPriorTightenAWeakEstimate) {
  // Few noisy matches: tilt and height are weakly determined; a prior at the truth (sigmas
  // 0.05 deg / 0.01 m, below what the matches give) must cut their mean errors at least in half.
  std::mt19937_64 rng(21);
  double tilt_free = 0, tilt_prior = 0, height_free = 0, height_prior = 0;
  int n = 0;
  for (int trial = 0; trial < 40; ++trial) {
    std::vector<Eigen::Vector2d> uv;
    std::vector<Eigen::Vector3d> p;
    MakeCorrespondences(KittiLike(), TruePose(), 8, 4.0, 0.0, &rng, &uv, &p);
    PnpOptions free_options;
    free_options.min_inliers = 6;
    free_options.ransac_reproj_error_px = 10.0;
    PnpOptions prior_options = free_options;
    prior_options.prior = PnpPosePrior::Of(TruePose(), Eigen::Vector3d::UnitZ(), 0.05, 0.01);
    const PnpResult a = EstimatePose(free_options, KittiLike(), uv, p);
    const PnpResult b = EstimatePose(prior_options, KittiLike(), uv, p);
    if (!a.success || !b.success) continue;
    double t, h;
    TiltHeightError(a.cam_from_map, TruePose(), &t, &h);
    tilt_free += t;
    height_free += h;
    TiltHeightError(b.cam_from_map, TruePose(), &t, &h);
    tilt_prior += t;
    height_prior += h;
    ++n;
  }
  ASSERT_GT(n, 30);
  EXPECT_LT(tilt_prior, 0.5 * tilt_free) << tilt_prior / n << " vs " << tilt_free / n << " deg";
  EXPECT_LT(height_prior, 0.5 * height_free) << height_prior / n << " vs " << height_free / n;
}

TEST(Pnp, UprightRansacRecoversPoseWithHalfOutliers) {
  // A tilt prior within 1 deg: hypotheses keep the prior's tilt (3-point upright RANSAC). The prior
  // here is the truth turned 8 deg about the up axis and shifted 1 m: only its tilt is used.
  std::mt19937_64 rng(23);
  Eigen::Isometry3d truth = TruePose();  // turned about the up axis: not the minimal rotation
  truth.linear() = truth.linear() * Eigen::AngleAxisd(0.6, Eigen::Vector3d::UnitZ());
  std::vector<Eigen::Vector2d> uv;
  std::vector<Eigen::Vector3d> p;
  MakeCorrespondences(KittiLike(), truth, 300, 0.5, 0.5, &rng, &uv, &p);
  Eigen::Isometry3d map_from_prior = truth.inverse();
  map_from_prior.linear() =
      Eigen::AngleAxisd(8.0 * M_PI / 180.0, Eigen::Vector3d::UnitZ()) * map_from_prior.linear();
  map_from_prior.translation() += Eigen::Vector3d(1.0, 0.0, 0.0);
  PnpOptions options;
  options.prior = PnpPosePrior::Of(map_from_prior.inverse(), Eigen::Vector3d::UnitZ(), 0.2, 0.0);
  options.refine_iterations = 0;  // the RANSAC hypothesis itself (re-fitted on its consensus)
  ASSERT_NEAR(options.prior.TiltDeg(truth), 0.0, 1e-6);
  const PnpResult r = EstimatePose(options, KittiLike(), uv, p);
  ASSERT_TRUE(r.success) << r.failure_reason;
  const PoseError e = ComputePoseError(r.cam_from_map, truth);
  EXPECT_LT(e.rotation_deg, 0.05);
  EXPECT_LT(e.center_m, 0.03);
  EXPECT_GT(r.num_inliers, 120);
  EXPECT_LT(r.num_inliers, 180);
  EXPECT_LT(options.prior.TiltDeg(r.cam_from_map), 1e-6);  // hypotheses keep the prior's tilt
}

TEST(Pnp, APriorDoesNotOverrideStrongData) {
  // 400 precise matches against a prior 2 deg / 0.5 m off at sigmas 1 deg / 0.25 m: the data wins.
  std::mt19937_64 rng(22);
  std::vector<Eigen::Vector2d> uv;
  std::vector<Eigen::Vector3d> p;
  MakeCorrespondences(KittiLike(), TruePose(), 400, 0.3, 0.0, &rng, &uv, &p);
  Eigen::Isometry3d map_from_wrong = TruePose().inverse();  // pitched 2 deg, 0.5 m higher
  map_from_wrong.linear() =
      map_from_wrong.linear() * Eigen::AngleAxisd(2.0 * M_PI / 180.0, Eigen::Vector3d::UnitX());
  map_from_wrong.translation() += Eigen::Vector3d(0, 0, 0.5);
  const Eigen::Isometry3d wrong = map_from_wrong.inverse();
  PnpOptions options;
  options.prior = PnpPosePrior::Of(wrong, Eigen::Vector3d::UnitZ(), 1.0, 0.25);
  ASSERT_GT(options.prior.TiltDeg(TruePose()), 1.5);
  ASSERT_NEAR(options.prior.HeightOffsetM(TruePose()), -0.5, 1e-9);
  const PnpResult r = EstimatePose(options, KittiLike(), uv, p);
  ASSERT_TRUE(r.success) << r.failure_reason;
  const PoseError e = ComputePoseError(r.cam_from_map, TruePose());
  EXPECT_LT(e.rotation_deg, 0.05);
  EXPECT_LT(e.center_m, 0.03);
  PnpOptions bad;
  bad.prior.tilt_sigma_deg = -1.0;
  EXPECT_THROW(bad.Check(), std::invalid_argument);
  bad.prior.tilt_sigma_deg = 1.0;
  bad.prior.up_in_map = Eigen::Vector3d(0, 0, 2);
  EXPECT_THROW(bad.Check(), std::invalid_argument);
}

TEST(Pnp, MatchesDecideWhenAConfidentPriorIsWrong) {
  // A prior 1 m off in height claiming 1 cm: refined under it, the consensus keeps too few
  // inliers, so it is refined by the matches alone and the true pose comes back.
  std::mt19937_64 rng(24);
  std::vector<Eigen::Vector2d> uv;
  std::vector<Eigen::Vector3d> p;
  MakeCorrespondences(KittiLike(), TruePose(), 200, 0.3, 0.2, &rng, &uv, &p);
  Eigen::Isometry3d map_from_wrong = TruePose().inverse();
  map_from_wrong.translation() += Eigen::Vector3d(0, 0, 1.0);
  PnpOptions options;
  options.prior = PnpPosePrior::Of(map_from_wrong.inverse(), Eigen::Vector3d::UnitZ(), 0.0, 0.01);
  const PnpResult r = EstimatePose(options, KittiLike(), uv, p);
  ASSERT_TRUE(r.success) << r.failure_reason;
  const PoseError e = ComputePoseError(r.cam_from_map, TruePose());
  EXPECT_LT(e.rotation_deg, 0.05);
  EXPECT_LT(e.center_m, 0.03);
  EXPECT_GT(r.num_inliers, 140);
}

TEST(Pnp, ExpSE3SmallAngleIsFirstOrder) {
  Eigen::Matrix<double, 6, 1> d;
  d << 0.01, -0.02, 0.03, 1e-4, -2e-4, 3e-4;
  const Eigen::Isometry3d T = ExpSE3(d);
  EXPECT_NEAR(T.translation().x(), 0.01, 1e-5);
  EXPECT_NEAR(Eigen::AngleAxisd(T.linear()).angle(), d.tail<3>().norm(), 1e-12);
}

}  // namespace
}  // namespace camreloc
