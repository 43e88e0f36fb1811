// The product's main job: the pose of a query camera in the map from a pose prior, or an honest
// failure. Stages (issue 4): hypotheses around the prior -> render + match + EPnP/RANSAC on each
// (reduced resolution) -> keep the best-verified one -> re-render and re-match until the update is
// small -> verdict (support, uncertainty, convergence) -> reproduction from perturbed starts.
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <functional>
#include <limits>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "localize/matcher.h"
#include "localize/pnp.h"
#include "localize/verdict.h"
#include "map/camera.h"
#include "map/io/frames_io.h"
#include "map/render/renderer.h"
#include "map/store/tiled_map.h"

namespace camreloc {

// Where the localizer gets map points: the clouds (map frame) to render for a camera pose, and
// whether a camera centre lies inside the map.
// `clouds` and `contains` may be called from several threads at once (the localizer's parallel
// rounds): the sources below allow it.
struct MapSource {
  std::function<std::vector<TilePtr>(const Camera&, const Eigen::Isometry3d& cam_from_map,
                                     double range_m)>
      clouds;
  std::function<bool(const Eigen::Vector3d& center_in_map)> contains;
  // Built from scans other than the query's own (a tiled map: map mode), not the scan taken with
  // the query image (single-frame mode): the finishing verdict for such maps applies
  // (kFromOtherScansVerdictSuffix).
  bool from_other_scans = false;
  // The LiDAR's vertical resolution seen in the map: the elevation step between its rings (deg,
  // EstimateRingSpacingDeg), NaN when unknown or not a single scan (tiled maps, several clouds).
  // Sparse scans (LocalizerOptions::sparse_ring_spacing_deg) get the verdict for them.
  double ring_spacing_deg = std::numeric_limits<double>::quiet_NaN();
  // Maps that keep each scan's points (TiledMap::has_scan_clouds): the same map drawn from only
  // the `count` scans whose sensors were nearest the camera centre of `cam_from_map`
  // (LocalizerOptions::map_scans). Empty for other sources.
  std::function<MapSource(const Eigen::Isometry3d& cam_from_map, int count)> nearest_scans;
  // Maps that also hold their scans' agreement (TiledMap::scan_agreement): the scan nearest the
  // camera centre and the others that agree with it within `max_offset_m`; the whole map itself
  // (num_scans 0) when every scan measured against the nearest one agrees. Empty otherwise.
  std::function<MapSource(const Eigen::Isometry3d& cam_from_map, double max_offset_m)>
      agreeing_scans;
  // The map's scans k (their indices) as a source of their own. Empty for other sources.
  std::function<MapSource(const std::vector<std::size_t>& scans)> only_scans;
  int num_scans = 0;  // scans drawn, in a source the functions above made (0: others)
  std::vector<std::size_t> drawn_scans;  // their indices, nearest the camera centre first
};
MapSource MapSourceFromTiledMap(TiledMap* map);  // the map must outlive the source
// LocalizerOptions::map_scans: the scans that agree with the one nearest the prior.
constexpr int kAgreeingScans = -1;
// What Localize draws of `map` from a prior: the `map_scans` scans nearest the prior's camera
// centre where the map keeps them (MapSource::nearest_scans), with kAgreeingScans those agreeing
// with the nearest within max_scan_offset_m (MapSource::agreeing_scans), else `map` itself.
MapSource DrawnPart(const MapSource& map, const Eigen::Isometry3d& prior_cam_from_map,
                    int map_scans, double max_scan_offset_m);
// Fixed clouds (e.g. a single scan: the paper's single-frame protocol); `contains` accepts camera
// centres within `radius_m` of any point's bounding box. One cloud: its ring spacing is measured.
MapSource MapSourceFromClouds(std::vector<TilePtr> clouds, double radius_m = 20.0);
// Where `frame`'s query is localized: `map` when given (it must outlive the source), else the
// frame's own scan (read here, in its lidar frame: the paper's single-frame protocol). Throws
// std::runtime_error naming the file when the scan cannot be read.
MapSource MapSourceForFrame(const Frame& frame, TiledMap* map);

// Camera axes, as moves on the ground (MovedOnGround).
enum class GroundAxis { kSideways = 0, kAlongView = 2 };

// `map_from_cam` with its centre moved by `offset_m` along camera axis `axis` projected on the
// ground (less its component along `up`, a unit vector), rotation unchanged; unmoved when that
// axis is `up`.
Eigen::Isometry3d MovedOnGround(Eigen::Isometry3d map_from_cam, const Eigen::Vector3d& up,
                                GroundAxis axis, double offset_m);

struct LocalizerOptions {
  RenderOptions render;
  MatcherOptions matcher;
  PnpOptions pnp;
  // Hypotheses: the prior turned about the map's up axis (through the camera centre) by each yaw
  // offset, shifted sideways (camera x axis projected on the ground) by each lateral offset and
  // along the view (camera z axis projected on the ground) by each forward offset.
  std::vector<double> yaw_offsets_deg = {0.0, -7.0, 7.0};
  std::vector<double> lateral_offsets_m = {0.0};
  std::vector<double> forward_offsets_m = {0.0};
  // When the prior's tilt is unknown (prior_tilt_sigma_deg 0, or too loose for
  // PnpPosePrior::KnowsTilt): with each yaw and lateral offset, the prior also pitched (about the
  // camera's x axis) by each of these offsets, and rolled (about its z axis) by each. A learned
  // grid matcher finds few matches in a render tilted 10 deg away from the image, and no later
  // round can recover a hypothesis that verified nothing. Empty (default): no tilt hypotheses;
  // e.g. {-6, 6}: five tilts per hypothesis, five times the hypotheses' time.
  std::vector<double> tilt_offsets_deg;
  // Map up axis; zero = the prior camera's -y axis (cameras are mounted roughly level).
  Eigen::Vector3d up_in_map = Eigen::Vector3d::Zero();
  double first_search_radius_px = 64.0;  // matcher window at a hypothesis (full-resolution px)
  double refine_first_search_radius_px =
      32.0;                               // first re-render round: near points may still be far off
  double refine_search_radius_px = 12.0;  // later rounds
  // Hypotheses are rendered and matched at this image scale (cheap ranking); the best ones are
  // then refined at refine_scale. 1 = full resolution. Pixel sizes of all options refer to scale 1.
  double hypothesis_scale = 0.5;
  double refine_scale = 0.5;  // image scale of the re-render + re-match rounds
  // Angular resolution. The matchers' sizes and the learned weights are made for KITTI's cameras
  // (focal length about 720 px at scale 1). A camera whose focal length is more than
  // reference_focal_tolerance (relative) away from reference_focal_px is first resized, in
  // effect, to that focal length: every scale and pixel size above (and the finishing stage's,
  // and the matchers' cell and patch sizes) refers to the camera resized to reference_focal_px,
  // so a 1936 x 1216 camera with a 2000 px focal length is matched at KITTI's pixels per degree
  // (its images are never enlarged: scales are capped at its full resolution). 0 = off (scales
  // refer to each camera's own pixels).
  double reference_focal_px = 720.0;
  double reference_focal_tolerance = 0.25;
  int hypothesis_ransac_iterations = 300;
  int refine_ransac_iterations = 500;
  // Hypotheses refined at full resolution: the best, plus the runners-up whose score is at least
  // refine_score_ratio of the best (at most max_refined_hypotheses in all).
  int max_refined_hypotheses = 1;
  double refine_score_ratio = 0.7;
  // Fallback when the refined winner has support (>= the verdict's min_inliers) but fails it:
  // the primary hypotheses not refined yet and the prior shifted sideways by each of
  // fallback_lateral_offsets_m (with each yaw offset) are ranked, the best fallback_hypotheses
  // of them refined, and the first that passes is reported (0 = report the winner's failure).
  int fallback_hypotheses = 2;
  std::vector<double> fallback_lateral_offsets_m = {-0.75, 0.75};
  // Retry along the view when no pose passed (after the fallback, also when no hypothesis
  // verified): the hypotheses again (each yaw and lateral offset, no tilt offsets) with the prior
  // shifted along the view by each of these offsets instead of forward_offsets_m, ranked, the
  // best retry_hypotheses refined, the first that passes reported. Queries that pass at once pay
  // nothing. Measured on real KITTI (README "Prior tilt and height", session 34): map mode
  // cmrnet 59 / 2 -> 72 / 3 of 104, paper 63 / 3 -> 74 / 4; single frame odometry 05 10 / 0 ->
  // 13 / 0 of 20. Empty: no retry.
  std::vector<double> retry_forward_offsets_m = {-1.0, 1.0};
  int retry_hypotheses = 2;
  int max_iterations = 3;  // re-render + re-match rounds per refined hypothesis
  // Cascade (a finishing stage): when set to a registered matcher type, the refined estimate of
  // `matcher` is refined again by that matcher at finish_scale (its options are the ones
  // `matcher` holds for that type, e.g. MatcherOptions::Of<DenseMatcherOptions>()), for up to
  // finish_iterations rounds from a first window of finish_first_search_radius_px. The verdict
  // and the reproduction check then judge the finishing matcher's estimate; when the finishing
  // rounds verify no pose, the first matcher's estimate is judged instead. Empty or "none": no
  // finish; "auto": the matcher's recommendation (Matcher::RecommendedFinish; the learned weights'
  // metadata can recommend dense). A grid matcher (learned, 1/8 cells) brings the pose into capture
  // range, a precise one ends it.
  std::string finish_matcher = "auto";
  // When the finishing rounds verify no pose or their estimate is rejected: judge the first
  // matcher's own estimate (true), or fail (false: measured on held-out KITTI places, the learned
  // matcher's own estimates did not reach the required precision, see README "Cascade").
  bool judge_first_when_finish_fails = false;
  double finish_scale = 1.0;
  // Splat spacing of the finishing rounds' renders (their RenderOptions::surface_spacing_m; 0: the
  // first matcher's, render.surface_spacing_m). Half the first matcher's: the dense matcher finds
  // the edges of lane markings and kerbs in the smaller splats, the learned network keeps the
  // splats it was trained on. Measured on real KITTI places with refitted verdicts (README
  // "Cascade"): single frame 60 -> 68 correct acceptances of 122 (1 wrong), map mode with the
  // maps' 0.05 m voxels 19 -> 34 of 104 (2 wrong).
  double finish_surface_spacing_m = 0.05;
  // Keypoint spacing of the first matcher's rounds and of the finishing rounds, as factors of the
  // matcher's own (MatchRequest::keypoint_spacing; the dense matcher's cell_px, 20 px). The finish
  // takes 0.7 (14 px cells, twice the keypoints): in map mode its estimates have few inliers
  // (15-50), and the reproduction check's perturbed starts often verified no pose. Measured on
  // held-out real KITTI places with every verdict gate open (README "Cascade"): final estimates
  // within 2 deg / 0.5 m 85 -> 94 of 122 single frame, 23 -> 31 of 52 in map mode.
  double keypoint_spacing = 1.0;
  double finish_keypoint_spacing = 0.7;
  int finish_iterations = 3;
  double finish_first_search_radius_px = 32.0;
  // When the finishing rounds verify no pose from the first matcher's estimate: they start again
  // from that estimate moved along its viewing direction on the ground (the camera z axis less its
  // up component; +: forward) by each of these offsets (m), one round each; the two starts with
  // the most support get the full rounds, and the better of them is judged. A forward-looking
  // camera's distance along its own axis is the part of the pose that distant points constrain
  // least: a grid matcher's estimate can drift metres along it while its rotation is right, out
  // of the finishing matcher's capture range. Empty: no further starts. Measured on held-out KITTI
  // places (README "Cascade"): 57 -> 60 correct estimates of 122, none wrong.
  std::vector<double> finish_forward_offsets_m = {-3.0, -2.0, -1.0, 1.0, 2.0, 3.0};
  // How many of those starts (the most supported after their one round) get the full rounds.
  int finish_forward_full_starts = 2;
  // Image scale of those starts' one round (the full rounds run at finish_scale): half
  // resolution ranks the starts for a quarter of a full-resolution round's time. Measured as
  // users run it (README "Cascade", session 31): odometry 05 1.71 -> 1.44 s per query (10 / 0
  // either way); over 16 sets 243 / 6 -> 234 / 7 correct / wrong accepted.
  double finish_forward_screen_scale = 0.5;
  // The same starts when the finishing rounds verify a pose that the verdict rejects (a competing
  // optimum along the view); the better of them, when it has more support than the rejected
  // estimate, is judged by the same verdict and reported when it passes. false: only when the
  // finishing rounds verify no pose. Measured as users run it (README "Cascade"): single frame
  // 81 -> 92 correct of 122, map mode 45 -> 55 correct of 104 (0 -> 2 wrong).
  bool finish_forward_when_rejected = true;
  double converged_rotation_deg = 0.05;
  double converged_translation_m = 0.02;
  // What the caller knows of the prior's tilt (deg: roll and pitch, where the up axis points in
  // the camera frame) and height (m: the camera centre along the up axis), as 1-sigma values, e.g.
  // a vehicle's IMU and the map's ground: every refinement keeps the estimate near the prior's
  // tilt and height by these sigmas (PnpPosePrior). 0: unknown (no prior on that part).
  double prior_tilt_sigma_deg = 0.0;
  double prior_height_sigma_m = 0.0;
  double max_correction_deg = 30.0;  // farther from the prior: failure "diverged"
  double max_correction_m = 6.0;
  // Honest success: the thresholds of the verdict on the final estimate (localize/verdict.h).
  // Unset: the matcher's own calibration (Matcher::CalibratedVerdict: the learned weights'
  // metadata), else VerdictOptions' defaults. finish_verdict judges the finishing matcher's
  // estimate: unset, the first matcher's calibration for estimates finished by that matcher (when
  // the prior's tilt is known, PnpPosePrior::KnowsTilt, its "<type>+prior" calibration first),
  // else the finishing matcher's own, else the defaults; in maps from other scans
  // (MapSource::from_other_scans), "<type>+prior+map" (tilt known) or "<type>+map" first, when
  // the matcher carries them; for a sparse scan (below), "<type>+prior+sparse" or
  // "<type>+sparse" first.
  std::optional<VerdictOptions> verdict;
  std::optional<VerdictOptions> finish_verdict;
  // A single scan whose rings lie this far apart or more (MapSource::ring_spacing_deg; KITTI's
  // HDL-64E 0.4 deg, a 32-beam sensor 0.7-1.3) is sparse: its renders give fewer matches, and a
  // correct estimate fewer inliers. 0: no scan is.
  double sparse_ring_spacing_deg = 0.6;
  // Which part of a map that keeps its scans every render of a query draws (README "Drawing the
  // scans nearest the prior"). Scans of one drive whose poses disagree by decimetres (GNSS/INS)
  // leave offset copies of each structure in the merged map.
  // - kAgreeingScans (default): where the map measured its scans' agreement (map build,
  //   scan_agreement.h), the scan nearest the prior's camera centre and those that agree with it
  //   within max_scan_offset_m; the whole map where all measured against it agree, or where
  //   nothing was measured. On KITTI raw drive 0009 mapped with its OXTS poses (cmrnet map mode,
  //   seeds 1 and 5) it took 10 / 9 correct / wrong of 52 to 20 / 2; maps with SLAM-grade or
  //   registered poses agree within 0.07 m and are drawn whole, as before.
  // - N > 0: the N scans whose sensors were nearest the prior's camera centre (MapSource::
  //   nearest_scans). Measured in cmrnet map mode (five seeds): 3 takes drive 0009 (registered
  //   poses) from 87 / 2 to 105 / 7 correct / wrong of 130, and KITTI seq 04 (official poses)
  //   from 95 / 3 to 86 / 7.
  // - 0: the whole map.
  int map_scans = kAgreeingScans;
  // Scans whose shared surfaces lie farther apart than this (scan_agreement.h) are not drawn
  // together under kAgreeingScans: a decimetre, below the error of a correct map-mode estimate
  // (median 0.15-0.2 m) and above the 0.069 m that the consistent maps measured here reach.
  double max_scan_offset_m = 0.10;
  // When nothing drawn from that part (the whole map, or more than this many agreeing scans) is
  // accepted, the query is localized once more from the retry_map_scans scans nearest the prior
  // (maps that keep their scans; 0: never). Estimates that the whole map pulls along the road
  // (drive 0009's tree-lined street, 1-4 m off) are then found from the nearest scans, where they
  // are sharper; the whole map's accepted ones stay as they were. README "Drawing the scans
  // nearest the prior".
  int retry_map_scans = 3;
  void Check() const;  // throws std::invalid_argument naming the bad field
};

struct StageTimings {
  // render / match / pnp: summed over the worker threads where rounds ran side by side (the
  // hypotheses, the verdict's starts), so together they may exceed total_ms (wall time).
  double render_ms = 0.0, match_ms = 0.0, pnp_ms = 0.0, total_ms = 0.0;
  // Wall time of a cascade's finishing stage within total_ms: its rounds from the first matcher's
  // estimate, the starts along the view (with their screening level's preparation) and its
  // verdict's reproduction check (0: no finish ran).
  double finish_ms = 0.0;
};

inline constexpr const char* kFinishFromEstimate = "estimate";
inline constexpr const char* kFinishAlongView = "along view";
inline constexpr const char* kFinishAlongViewAfterRejection = "along view after rejection";

struct LocalizationResult {
  bool success = false;
  std::string
      failure_reason;  // set when !success; cam_from_map is then the last estimate, not a result
  Eigen::Isometry3d cam_from_map = Eigen::Isometry3d::Identity();
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();  // see PnpResult
  int num_matches = 0;
  int num_inliers = 0;
  double rms_reproj_error_px = 0.0;
  std::vector<Match> matches;     // of the final round (render pixel = exact point projection)
  std::vector<char> inlier_mask;  // per match
  // Winning hypothesis: yaw-major index (then lateral offset, forward offset, tilt: none, each
  // pitch, each roll offset); the fallback's lateral ones follow, then the retry's.
  int hypothesis = -1;
  // Scans of the map drawn (LocalizerOptions::map_scans; 0: the whole map or a single scan).
  int map_scans = 0;
  std::vector<std::size_t> drawn_scans;  // their indices (MapSource::drawn_scans)
  // LocalizerOptions::retry_map_scans ran (the result is the retry's when it succeeded, else
  // the first part's, its failure_reason followed by the retry's).
  bool retried_map_scans = false;
  int iterations = 0;  // refinement rounds on the winning hypothesis (finishing rounds included)
  // The matcher whose final round gives the estimate: options.matcher.type, or
  // options.finish_matcher when the finishing stage verified a pose.
  std::string final_matcher;
  // Where the finishing rounds that give the estimate started (empty when they do not give it):
  // kFinishFromEstimate, kFinishAlongView (the finish verified no pose from the first matcher's
  // estimate) or kFinishAlongViewAfterRejection (it verified one that the verdict rejected).
  std::string finish_start;
  double spread = 0.0;            // fraction of 4x4 image cells holding an inlier (final round)
  double final_update_deg = 0.0;  // pose update of the final round over the pose it was rendered at
  double final_update_m = 0.0;
  double sigma_rotation_deg = 0.0;  // 1-sigma bounds from the covariance (largest eigenvalue)
  double sigma_translation_m = 0.0;
  // Reproduction check: the largest distance of the poses re-refined from the perturbed starts
  // (NaN when it did not run, infinite when a start verified no pose).
  double reproduction_deg = NAN, reproduction_m = NAN;
  // Its starts along the view and sideways (VerdictOptions::verify_forward_m, verify_lateral_m):
  // the most inliers of one that landed outside the tolerances (0 when none did) and how far from
  // the estimate it landed (NaN when they did not run). When that start replaced the estimate
  // (verify_forward_switch_ratio), along_switch_m is how far it moved the estimate (NaN
  // otherwise), and the new estimate is not checked from such starts again (these fields 0 / NaN).
  int along_competitor_inliers = 0;
  double along_competitor_m = NAN;
  double along_switch_m = NAN;
  std::string verdict_source;  // VerdictOptions::source of the verdict that judged the estimate
  // Diagnostics of the final round (where the signal is lost): the matcher's own match count
  // before lifting to 3D, each kept match's map point (same order as `matches`), the image scale
  // of the round's pixels and its RANSAC inlier threshold (in those pixels).
  int num_raw_matches = 0;
  std::vector<Eigen::Vector3d> match_points_in_map;
  double match_scale = 1.0;
  double inlier_threshold_px = 0.0;
  StageTimings timings;
};

// How many times the reference focal length `camera`'s is (LocalizerOptions::reference_focal_px):
// 1 when normalization is off or the camera is within the tolerance. Scale s of the options is
// image scale s / factor of `camera` (capped at 1).
double FocalNormalization(const LocalizerOptions& options, const Camera& camera);
// The same with explicit reference and tolerance (0 reference: off).
double FocalNormalization(const Camera& camera, double reference_focal_px, double tolerance);
// The tilt offsets the hypotheses are tried with: options.tilt_offsets_deg where the prior's tilt
// is unknown (not PnpPosePrior::KnowsTilt(options.prior_tilt_sigma_deg)), else none.
std::vector<double> TiltHypothesesDeg(const LocalizerOptions& options);
// The image scale of options scale `scale` for a camera `focal_factor` times the reference focal
// length: `scale` itself at factor 1, else scale / focal_factor capped at 1 (never enlarged).
double NormalizedImageScale(double scale, double focal_factor);

class Localizer {
 public:
  explicit Localizer(const LocalizerOptions& options);
  // query: the camera image (any depth/channels; converted to gray), of camera's size.
  // Throws std::invalid_argument on malformed input (wrong image size, non-finite prior).
  LocalizationResult Localize(const MapSource& map, const Camera& camera, const cv::Mat& query,
                              const Eigen::Isometry3d& prior_cam_from_map) const;
  // The finishing matcher in use (finish_matcher resolved; empty: none).
  const std::string& finish_matcher() const { return finish_type_; }
  // The verdicts in use: of the first matcher's estimates and of the finishing matcher's.
  const VerdictOptions& verdict() const { return verdict_; }
  const VerdictOptions& finish_verdict(bool from_other_scans = false, bool sparse = false) const {
    return from_other_scans ? map_finish_verdict_
           : sparse         ? sparse_finish_verdict_
                            : finish_verdict_;
  }
  // Whether `map` is a sparse scan (LocalizerOptions::sparse_ring_spacing_deg).
  bool IsSparse(const MapSource& map) const;

 private:
  LocalizerOptions options_;
  std::unique_ptr<Matcher> matcher_;
  std::unique_ptr<Matcher> finisher_;        // null: no finishing stage
  std::string finish_type_;                  // finish_matcher resolved
  VerdictOptions verdict_, finish_verdict_;  // resolved (options, the matcher's, the defaults)
  VerdictOptions map_finish_verdict_;        // for maps from other scans (else finish_verdict_)
  VerdictOptions sparse_finish_verdict_;     // for sparse scans (else finish_verdict_)
};

}  // namespace camreloc
