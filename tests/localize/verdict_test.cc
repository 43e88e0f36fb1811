// The verdict's thresholds (localize/verdict.h) and their calibration on samples with ground truth
// (localize/eval/verdict_fit.h).
#include "localize/verdict.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <random>

#include "localize/eval/verdict_fit.h"
#include "test_support.h"

namespace camreloc {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

VerdictFeatures Good() {
  VerdictFeatures f;
  f.inliers = 80;
  f.matches = 120;
  f.spread = 0.6;
  f.sigma_rotation_deg = 0.05;
  f.sigma_translation_m = 0.03;
  f.step_deg = 0.02;
  f.step_m = 0.01;
  f.reproduction_deg = 0.1;
  f.reproduction_m = 0.05;
  return f;
}

TEST(Verdict, EachGateNamesWhatFailed) {
  const VerdictOptions o;
  EXPECT_TRUE(Accepts(o, Good()));
  struct Case {
    std::function<void(VerdictFeatures*)> spoil;
    std::string reason;
  };
  for (const Case& c : {Case{[](VerdictFeatures* f) { f->inliers = 20; }, "too few inliers (20)"},
                        Case{[](VerdictFeatures* f) { f->matches = 400; }, "inlier ratio"},
                        Case{[](VerdictFeatures* f) { f->spread = 0.1; }, "cover too little"},
                        Case{[](VerdictFeatures* f) { f->sigma_rotation_deg = 1; }, "uncertain"},
                        Case{[](VerdictFeatures* f) { f->sigma_translation_m = NAN; }, "uncertain"},
                        Case{[](VerdictFeatures* f) { f->step_m = 2; }, "did not converge"}}) {
    VerdictFeatures f = Good();
    c.spoil(&f);
    EXPECT_NE(SupportFailure(o, f).find(c.reason), std::string::npos) << SupportFailure(o, f);
    EXPECT_FALSE(Accepts(o, f));
  }
  VerdictFeatures f = Good();
  f.reproduction_deg = 2.0;
  EXPECT_TRUE(SupportFailure(o, f).empty());
  EXPECT_NE(ReproductionFailure(o, f).find("apart"), std::string::npos);
  f.reproduction_m = kInf;
  EXPECT_NE(ReproductionFailure(o, f).find("no pose verified"), std::string::npos);
  f.reproduction_deg = f.reproduction_m = NAN;
  EXPECT_NE(ReproductionFailure(o, f).find("did not run"), std::string::npos);
  VerdictOptions no_replay = o;
  no_replay.verify = false;
  EXPECT_TRUE(Accepts(no_replay, f));
  // Permissive: only the reproduction's failure to verify a pose and < 4 inliers reject.
  VerdictFeatures weak = Good();
  weak.inliers = 5;
  weak.matches = 100;
  weak.spread = 0.0;
  weak.sigma_rotation_deg = weak.step_deg = weak.reproduction_deg = 50.0;
  EXPECT_TRUE(Accepts(VerdictOptions::Permissive(), weak));
  weak.reproduction_deg = kInf;
  EXPECT_FALSE(Accepts(VerdictOptions::Permissive(), weak));
}

TEST(Verdict, JsonRoundTripsWithOpenGatesAndNamesBadFields) {
  VerdictOptions o = VerdictOptions::Permissive();
  o.min_inliers = 23;
  o.max_step_deg = 0.7;
  o.verify_yaw_deg = 1.5;
  o.verify_forward_m = 1.5;
  o.verify_forward_switch_ratio = 1.25;
  o.verify_lateral_m = 0.75;
  const VerdictOptions back = VerdictFromJson(VerdictToJson(o), "mem.json");
  EXPECT_EQ(VerdictToJson(back), VerdictToJson(o));
  EXPECT_TRUE(std::isinf(back.max_sigma_rotation_deg));
  EXPECT_EQ(back.min_inliers, 23);
  EXPECT_EQ(back.verify_forward_m, 1.5);
  EXPECT_EQ(back.verify_forward_switch_ratio, 1.25);
  EXPECT_EQ(back.verify_lateral_m, 0.75);
  EXPECT_EQ(back.source, "mem.json");
  // Missing fields keep their defaults; unknown ones (the fit record) are ignored.
  const VerdictOptions partial = VerdictFromJson(R"({"min_spread": 0.5, "fit": {}})", "p.json");
  EXPECT_EQ(partial.min_spread, 0.5);
  EXPECT_EQ(partial.min_inliers, VerdictOptions{}.min_inliers);
  test::ExpectError([] { VerdictFromJson("[1, 2]", "a.json"); }, {"a.json", "not a JSON object"});
  test::ExpectError([] { VerdictFromJson(R"({"verify": 1})", "b.json"); }, {"b.json", "verify"});
  test::ExpectError([] { VerdictFromJson(R"({"min_inliers": 2})", "c.json"); },
                    {"c.json", "min_inliers"});
  test::ExpectError([] { VerdictFromJson(R"({"min_inlier_ratio": 1.5})", "d.json"); },
                    {"d.json", "min_inlier_ratio"});
  test::ExpectError([] { VerdictFromJson(R"({"verify_forward_m": -1})", "e.json"); },
                    {"e.json", "verify_forward_m"});
  test::ExpectError([] { VerdictFromJson(R"({"verify_forward_switch_ratio": 0.5})", "f.json"); },
                    {"f.json", "verify_forward_switch_ratio"});
  test::ExpectError([] { VerdictFromJson(R"({"verify_lateral_m": -0.5})", "g.json"); },
                    {"g.json", "verify_lateral_m"});
  test::ExpectError([] { ReadVerdictFile("/nonexistent/v.json"); }, {"/nonexistent/v.json"});
}

// Samples where correct estimates have many inliers and reproduce, and wrong ones are a mix: some
// with few inliers, some with many inliers that do not reproduce (a competing optimum).
std::vector<VerdictSample> MixedSamples(int n, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<VerdictSample> out;
  for (int k = 0; k < n; ++k) {
    VerdictSample s;
    s.eligible = true;
    s.features = Good();
    const double r = u(rng);
    if (r < 0.5) {  // correct
      s.correct = true;
      s.features.inliers = 40 + static_cast<int>(60 * u(rng));
      s.features.reproduction_deg = 0.3 * u(rng);
    } else if (r < 0.75) {  // wrong, weak support
      s.features.inliers = 8 + static_cast<int>(25 * u(rng));
      s.features.reproduction_deg = 2.0 * u(rng);
    } else {  // wrong, strong support, not reproduced
      s.features.inliers = 40 + static_cast<int>(60 * u(rng));
      s.features.reproduction_deg = 0.6 + 3.0 * u(rng);
    }
    s.features.matches = 2 * s.features.inliers;
    out.push_back(s);
  }
  return out;
}

TEST(VerdictFit, TheReproductionToleranceNeverExceedsWhatCountsAsCorrect) {
  // Every sample correct: nothing forces a reproduction gate, yet re-refinements that land
  // farther apart than the correctness tolerance cannot vouch for an estimate.
  std::vector<VerdictSample> samples = MixedSamples(60, 5);
  for (VerdictSample& s : samples) s.correct = true;
  samples[0].features.reproduction_deg = 2.9;  // accepted only without the caps
  samples[1].features.reproduction_m = 0.8;
  VerdictFitOptions options;
  options.base.verify_yaw_deg = 0.5;
  options.base.verify_shift_m = 0.2;
  options.base.verify_forward_m = 1.5;
  options.base.verify_lateral_m = 1.0;
  const VerdictFit fit = FitVerdict(samples, options);
  ASSERT_TRUE(fit.feasible);
  EXPECT_LE(fit.verdict.verify_tolerance_deg, options.correct_deg);
  EXPECT_LE(fit.verdict.verify_tolerance_m, options.correct_m);
  EXPECT_FALSE(Accepts(fit.verdict, samples[0].features));
  EXPECT_FALSE(Accepts(fit.verdict, samples[1].features));
  int reproduced = 0;  // within the caps: all of them accepted (every sample is correct)
  for (const VerdictSample& s : samples)
    reproduced += s.features.reproduction_deg <= 2.0 && s.features.reproduction_m <= 0.5;
  EXPECT_LT(reproduced, 59);
  EXPECT_EQ(fit.point.accepted, reproduced);
  // The start offsets the samples were measured with are the verdict's.
  EXPECT_EQ(fit.verdict.verify_yaw_deg, 0.5);
  EXPECT_EQ(fit.verdict.verify_shift_m, 0.2);
  EXPECT_EQ(fit.verdict.verify_forward_m, 1.5);
  EXPECT_EQ(fit.verdict.verify_lateral_m, 1.0);
  // A stricter notion of correct caps it lower.
  options.correct_deg = 1.0;
  EXPECT_LE(FitVerdict(samples, options).verdict.verify_tolerance_deg, 1.0);
}

TEST(VerdictFit, SeparatesCorrectFromWrongAtTheRequiredPrecision) {
  const std::vector<VerdictSample> samples = MixedSamples(200, 3);
  VerdictFitOptions options;
  const VerdictFit fit = FitVerdict(samples, options);
  ASSERT_TRUE(fit.feasible);
  EXPECT_EQ(fit.n, 200);
  EXPECT_GE(fit.point.precision, 0.95);
  EXPECT_GT(fit.point.recall, 0.9);  // the two gates that separate them are found
  EXPECT_LE(fit.verdict.verify_tolerance_deg, 0.6);
  EXPECT_TRUE(fit.verdict.verify);
  // The fitted verdict scores the same through Evaluate and is what the curve holds at 0.95.
  const VerdictOperatingPoint again = Evaluate(fit.verdict, samples);
  EXPECT_EQ(again.accepted, fit.point.accepted);
  ASSERT_FALSE(fit.curve.empty());
  for (std::size_t k = 1; k < fit.curve.size(); ++k)
    EXPECT_GE(fit.curve[k].min_precision, fit.curve[k - 1].min_precision);
  // On fresh samples of the same kind, it generalizes.
  const VerdictOperatingPoint held_out = Evaluate(fit.verdict, MixedSamples(200, 4));
  EXPECT_GE(held_out.precision, 0.9);
  EXPECT_GT(held_out.recall, 0.8);
  // The file round-trips into the same thresholds.
  const std::string json = VerdictFitToJson(fit, options, {"a/summary.json"});
  EXPECT_EQ(VerdictToJson(VerdictFromJson(json, "fit.json")), VerdictToJson(fit.verdict));
  EXPECT_EQ(nlohmann::json::parse(json)["fit"]["eligible"], 200);
}

// The fit is the best verdict the search finds for the required precision, from whichever
// target's search found it: no point of the curve that reaches the required precision (as
// guarded) accepts more correct estimates.
TEST(VerdictFit, NoCurvePointAtTheRequiredPrecisionBeatsTheFit) {
  for (const std::uint32_t seed : {3u, 7u, 11u, 19u, 23u}) {
    for (const int n : {30, 80, 200}) {
      const std::vector<VerdictSample> samples = MixedSamples(n, seed);
      const VerdictFit fit = FitVerdict(samples, VerdictFitOptions{});
      for (const VerdictOperatingPoint& p : fit.curve) {
        if (static_cast<double>(p.correct_accepted) / (p.accepted + 1) < 0.95) continue;
        EXPECT_TRUE(fit.feasible) << "seed " << seed << " n " << n;
        EXPECT_GE(fit.point.correct_accepted, p.correct_accepted)
            << "seed " << seed << " n " << n << " target " << p.min_precision;
      }
    }
  }
}

TEST(VerdictFit, RejectsEverythingWhenNoSettingIsPreciseEnough) {
  // Correct and wrong estimates with identical features: nothing separates them.
  std::vector<VerdictSample> samples;
  for (int k = 0; k < 40; ++k) {
    VerdictSample s;
    s.eligible = true;
    s.features = Good();
    s.correct = k % 2 == 0;
    samples.push_back(s);
  }
  const VerdictFit fit = FitVerdict(samples, VerdictFitOptions{});
  EXPECT_FALSE(fit.feasible);
  EXPECT_EQ(fit.point.accepted, 0);
  for (const VerdictSample& s : samples) EXPECT_FALSE(Accepts(fit.verdict, s.features));
  // Its reason says so (not "too few inliers" for an estimate with plenty).
  EXPECT_NE(SupportFailure(fit.verdict, Good()).find("accepts no estimate"), std::string::npos)
      << SupportFailure(fit.verdict, Good());
  EXPECT_THROW(FitVerdict({}, VerdictFitOptions{}), std::invalid_argument);
}

TEST(VerdictFit, ReadsPermissiveEvalRowsAndRefusesOthers) {
  const std::string path = test::TempPath("verdict_fit", "summary.json");
  nlohmann::json row = {{"success", true},
                        {"failure_reason", ""},
                        {"inliers", 50},
                        {"matches", 80},
                        {"spread", 0.5},
                        {"sigma_rotation_deg", 0.1},
                        {"sigma_translation_m", 0.05},
                        {"final_update_deg", 0.01},
                        {"final_update_m", 0.01},
                        {"reproduction_deg", 0.2},
                        {"reproduction_m", 0.1},
                        {"e_r_deg", 0.5},
                        {"e_t_m", 0.2}};
  nlohmann::json unreproduced = row;
  unreproduced["success"] = false;
  unreproduced["failure_reason"] = "not reproduced from a perturbed start (no pose verified)";
  unreproduced["reproduction_deg"] = unreproduced["reproduction_m"] = "inf";
  unreproduced["e_r_deg"] = 4.0;
  nlohmann::json diverged = row;
  diverged["success"] = false;
  diverged["failure_reason"] = "diverged (moved 40 deg / 1 m from the prior)";
  diverged["reproduction_deg"] = diverged["reproduction_m"] = nullptr;
  test::WriteText(path, nlohmann::json{{"samples", {row, unreproduced, diverged}}}.dump());
  const std::vector<VerdictSample> samples = ReadVerdictSamples(path, VerdictFitOptions{});
  ASSERT_EQ(samples.size(), 3u);
  EXPECT_TRUE(samples[0].eligible && samples[0].correct);
  EXPECT_TRUE(samples[1].eligible);
  EXPECT_FALSE(samples[1].correct);
  EXPECT_TRUE(std::isinf(samples[1].features.reproduction_deg));
  EXPECT_FALSE(samples[2].eligible);
  // Only the rows of one final matcher.
  nlohmann::json finished = row;
  finished["final_matcher"] = "dense";
  test::WriteText(path, nlohmann::json{{"samples", {row, finished, diverged}}}.dump());
  VerdictFitOptions dense_only;
  dense_only.final_matcher = "dense";
  const std::vector<VerdictSample> dense = ReadVerdictSamples(path, dense_only);
  ASSERT_EQ(dense.size(), 1u);
  EXPECT_EQ(dense[0].final_matcher, "dense");
  // An accepted row without a reproduction distance: the run was not permissive.
  row["reproduction_deg"] = nullptr;
  test::WriteText(path, nlohmann::json{{"samples", {row}}}.dump());
  test::ExpectError([&] { ReadVerdictSamples(path, VerdictFitOptions{}); },
                    {path, "samples[0]", "--verdict permissive"});
  row.erase("spread");
  test::WriteText(path, nlohmann::json{{"samples", {row}}}.dump());
  test::ExpectError([&] { ReadVerdictSamples(path, VerdictFitOptions{}); },
                    {"samples[0]", "spread"});
  test::WriteText(path, "{}");
  test::ExpectError([&] { ReadVerdictSamples(path, VerdictFitOptions{}); }, {path, "samples"});
}

}  // namespace
}  // namespace camreloc
