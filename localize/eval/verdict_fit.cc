#include "localize/eval/verdict_fit.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <functional>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>
#include <stdexcept>

namespace camreloc {
namespace {

using nlohmann::json;
constexpr double kOpen = std::numeric_limits<double>::infinity();

// One searched threshold: its candidate values (open first) and how to set it.
struct Knob {
  std::vector<double> values;
  std::function<void(VerdictOptions*, double)> set;
};

std::vector<double> Candidates(const std::vector<VerdictSample>& samples,
                               const std::function<double(const VerdictFeatures&)>& feature,
                               double open, double cap) {
  std::set<double> values{open};
  for (const VerdictSample& s : samples) {
    const double v = feature(s.features);
    if (s.eligible && std::isfinite(v) && v <= cap) values.insert(v);
  }
  std::vector<double> out(values.begin(), values.end());
  // Open first: ties keep the loosest setting.
  std::stable_partition(out.begin(), out.end(), [open](double v) { return v == open; });
  return out;
}

// The reproduction tolerances are capped at what counts as correct: when re-refinements from
// perturbed starts land farther from the estimate than that, it cannot be known to be correct.
// Measured (learned + dense finish, real KITTI): an open tolerance accepted 2 wrong estimates of
// 39 (reproduced to 3.1 and 4.1 deg) and a map-mode one 5 deg off (2.9 deg). With the shipped
// verdict's starts (0.5 deg / 0.2 m, README "Cascade and the verdict's calibration") the wrong
// estimates also stand out in metres (0.50-0.55 m) while 41 correct ones reproduce within 0.5 m.
std::vector<Knob> Knobs(const std::vector<VerdictSample>& samples,
                        const VerdictFitOptions& options) {
  using F = VerdictFeatures;
  std::vector<Knob> knobs;
  // cap: the loosest value a max_* knob may take (its open value then).
  const auto add = [&](std::function<double(const F&)> feature, double open,
                       std::function<void(VerdictOptions*, double)> set, double cap = kOpen) {
    knobs.push_back({Candidates(samples, feature, open, cap), std::move(set)});
  };
  add([](const F& f) { return f.inliers; }, 4,
      [](VerdictOptions* o, double v) { o->min_inliers = std::max(4, static_cast<int>(v)); });
  add([](const F& f) { return f.matches > 0 ? double(f.inliers) / f.matches : 0.0; }, 0.0,
      [](VerdictOptions* o, double v) { o->min_inlier_ratio = v; });
  add([](const F& f) { return f.spread; }, 0.0,
      [](VerdictOptions* o, double v) { o->min_spread = v; });
  add([](const F& f) { return f.sigma_rotation_deg; }, kOpen,
      [](VerdictOptions* o, double v) { o->max_sigma_rotation_deg = v; });
  add([](const F& f) { return f.sigma_translation_m; }, kOpen,
      [](VerdictOptions* o, double v) { o->max_sigma_translation_m = v; });
  add([](const F& f) { return f.step_deg; }, kOpen,
      [](VerdictOptions* o, double v) { o->max_step_deg = v; });
  add([](const F& f) { return f.step_m; }, kOpen,
      [](VerdictOptions* o, double v) { o->max_step_m = v; });
  add([](const F& f) { return f.reproduction_deg; }, options.correct_deg,
      [](VerdictOptions* o, double v) { o->verify_tolerance_deg = v; }, options.correct_deg);
  add([](const F& f) { return f.reproduction_m; }, options.correct_m,
      [](VerdictOptions* o, double v) { o->verify_tolerance_m = v; }, options.correct_m);
  return knobs;
}

// Conservative precision: as if one more accepted sample were wrong.
double GuardedPrecision(const VerdictOperatingPoint& p) {
  return static_cast<double>(p.correct_accepted) / (p.accepted + 1);
}

// Better: feasible beats infeasible; among feasible, more correct accepted, then fewer accepted
// (fewer wrong ones); among infeasible, the higher guarded precision.
bool Better(const VerdictOperatingPoint& a, const VerdictOperatingPoint& b, double min_precision) {
  const bool fa = GuardedPrecision(a) >= min_precision, fb = GuardedPrecision(b) >= min_precision;
  if (fa != fb) return fa;
  if (fa) {
    if (a.correct_accepted != b.correct_accepted) return a.correct_accepted > b.correct_accepted;
    return a.accepted < b.accepted;
  }
  return GuardedPrecision(a) > GuardedPrecision(b);
}

VerdictOptions FitAt(const std::vector<VerdictSample>& samples, const std::vector<Knob>& knobs,
                     const VerdictFitOptions& options, double min_precision) {
  VerdictOptions best = VerdictOptions::Permissive();
  best.verify = true;
  best.verify_yaw_deg = options.base.verify_yaw_deg;
  best.verify_shift_m = options.base.verify_shift_m;
  best.verify_forward_m = options.base.verify_forward_m;
  best.verify_forward_switch_ratio = options.base.verify_forward_switch_ratio;
  best.verify_lateral_m = options.base.verify_lateral_m;
  best.verify_screen_ratio = options.base.verify_screen_ratio;
  best.verify_tolerance_deg = options.correct_deg;  // the caps (see Knobs)
  best.verify_tolerance_m = options.correct_m;
  VerdictOperatingPoint best_point = Evaluate(best, samples);
  for (int pass = 0; pass < 20; ++pass) {
    bool improved = false;
    for (const Knob& knob : knobs) {
      for (const double v : knob.values) {
        VerdictOptions trial = best;
        knob.set(&trial, v);
        const VerdictOperatingPoint p = Evaluate(trial, samples);
        if (Better(p, best_point, min_precision)) {
          best = trial;
          best_point = p;
          improved = true;
        }
      }
    }
    if (!improved) break;
  }
  return best;
}

double Number(const json& row, const char* field, const std::string& where) {
  if (!row.contains(field)) throw std::runtime_error(where + ": no field '" + field + "'");
  const json& v = row[field];
  if (v.is_number()) return v.get<double>();
  if (v.is_null()) return std::numeric_limits<double>::quiet_NaN();
  if (v.is_string() && v.get<std::string>() == "inf") return kOpen;
  throw std::runtime_error(where + ": field '" + field + "' is not a number");
}

}  // namespace

void VerdictFitOptions::Check() const {
  if (!(min_precision > 0 && min_precision <= 1))
    throw std::invalid_argument("VerdictFitOptions.min_precision must be in (0, 1]");
  if (!(correct_deg > 0) || !(correct_m > 0))
    throw std::invalid_argument("VerdictFitOptions.correct_deg / correct_m must be > 0");
  base.Check();
}

VerdictOperatingPoint Evaluate(const VerdictOptions& verdict,
                               const std::vector<VerdictSample>& samples) {
  VerdictOperatingPoint p;
  int correct = 0;
  for (const VerdictSample& s : samples) {
    correct += s.eligible && s.correct;
    if (!s.eligible || !Accepts(verdict, s.features)) continue;
    ++p.accepted;
    p.correct_accepted += s.correct;
  }
  p.precision = p.accepted > 0 ? static_cast<double>(p.correct_accepted) / p.accepted
                               : std::numeric_limits<double>::quiet_NaN();
  p.recall = correct > 0 ? static_cast<double>(p.correct_accepted) / correct : 0.0;
  return p;
}

VerdictFit FitVerdict(const std::vector<VerdictSample>& samples, const VerdictFitOptions& options) {
  options.Check();
  if (samples.empty()) throw std::invalid_argument("FitVerdict: no samples");
  VerdictFit fit;
  fit.n = static_cast<int>(samples.size());
  for (const VerdictSample& s : samples) {
    fit.eligible += s.eligible;
    fit.correct += s.eligible && s.correct;
  }
  const std::vector<Knob> knobs = Knobs(samples, options);
  // The coordinate search depends on its target (it climbs towards that precision first, then
  // towards support), and a search at a lower target can end at a verdict that reaches a higher
  // one: every target's search is a start, the best of them at the required precision the fit.
  // (Measured: cmrnet map-mode samples, session 29: 0 accepted from the 0.95 search, 20 of 20
  // from the 0.9 one.)
  std::vector<double> targets = {0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 0.98, 1.0};
  const std::size_t curve_size = targets.size();
  const auto required = std::find(targets.begin(), targets.end(), options.min_precision);
  const std::size_t first = required - targets.begin();  // the required target's own search
  if (required == targets.end()) targets.push_back(options.min_precision);
  std::vector<VerdictOptions> starts;
  for (const double target : targets) starts.push_back(FitAt(samples, knobs, options, target));
  fit.verdict = starts[first];
  VerdictOperatingPoint best = Evaluate(fit.verdict, samples);
  for (const VerdictOptions& start : starts) {
    const VerdictOperatingPoint p = Evaluate(start, samples);
    if (Better(p, best, options.min_precision)) {
      fit.verdict = start;
      best = p;
    }
  }
  fit.point = Evaluate(fit.verdict, samples);
  fit.point.min_precision = options.min_precision;
  fit.feasible = GuardedPrecision(fit.point) >= options.min_precision;
  if (!fit.feasible) {
    // Nothing reaches the target: a verdict that accepts nothing (no inlier count is that high).
    fit.verdict.min_inliers = VerdictOptions::kAcceptsNothing;
    fit.point = Evaluate(fit.verdict, samples);
    fit.point.min_precision = options.min_precision;
  }
  for (std::size_t k = 0; k < curve_size; ++k) {
    VerdictOperatingPoint p = Evaluate(starts[k], samples);
    p.min_precision = targets[k];
    if (GuardedPrecision(p) >= targets[k]) fit.curve.push_back(p);
  }
  return fit;
}

std::vector<VerdictSample> ReadVerdictSamples(const std::string& summary_json,
                                              const VerdictFitOptions& options) {
  std::ifstream in(summary_json);
  if (!in) throw std::runtime_error(summary_json + ": cannot read");
  const json j = json::parse(in, nullptr, false);
  if (j.is_discarded() || !j.is_object() || !j.contains("samples") || !j["samples"].is_array())
    throw std::runtime_error(summary_json + ": not an eval summary.json (no 'samples' array)");
  std::vector<VerdictSample> out;
  for (std::size_t k = 0; k < j["samples"].size(); ++k) {
    const json& row = j["samples"][k];
    const std::string where = summary_json + ": samples[" + std::to_string(k) + "]";
    if (!row.is_object()) throw std::runtime_error(where + ": not an object");
    if (!row.contains("success") || !row["success"].is_boolean() ||
        !row.contains("failure_reason") || !row["failure_reason"].is_string())
      throw std::runtime_error(where + ": no 'success' / 'failure_reason'");
    VerdictSample s;
    VerdictFeatures& f = s.features;
    f.inliers = static_cast<int>(Number(row, "inliers", where));
    f.matches = static_cast<int>(Number(row, "matches", where));
    f.spread = Number(row, "spread", where);
    f.sigma_rotation_deg = Number(row, "sigma_rotation_deg", where);
    f.sigma_translation_m = Number(row, "sigma_translation_m", where);
    f.step_deg = Number(row, "final_update_deg", where);
    f.step_m = Number(row, "final_update_m", where);
    f.reproduction_deg = Number(row, "reproduction_deg", where);
    f.reproduction_m = Number(row, "reproduction_m", where);
    const std::string reason = row["failure_reason"].get<std::string>();
    // With every gate open, an estimate fails only by diverging, by having no final round or too
    // few inliers, or when a perturbed start verified no pose (infinite reproduction distance).
    s.eligible = row["success"].get<bool>() || reason.rfind("not reproduced", 0) == 0;
    if (s.eligible && (std::isnan(f.reproduction_deg) || std::isnan(f.reproduction_m))) {
      throw std::runtime_error(
          where + ": no reproduction distance: run the eval with --verdict permissive");
    }
    s.correct = Number(row, "e_r_deg", where) < options.correct_deg &&
                Number(row, "e_t_m", where) < options.correct_m;
    if (row.contains("final_matcher") && row["final_matcher"].is_string())
      s.final_matcher = row["final_matcher"].get<std::string>();
    if (!options.final_matcher.empty() && s.final_matcher != options.final_matcher) continue;
    out.push_back(s);
  }
  return out;
}

std::string VerdictFitToJson(const VerdictFit& fit, const VerdictFitOptions& options,
                             const std::vector<std::string>& sources) {
  json j = json::parse(VerdictToJson(fit.verdict));
  const auto point = [](const VerdictOperatingPoint& p) {
    json o = {{"min_precision", p.min_precision},
              {"accepted", p.accepted},
              {"correct_accepted", p.correct_accepted},
              {"recall", p.recall}};
    o["precision"] = std::isnan(p.precision) ? json(nullptr) : json(p.precision);
    return o;
  };
  json curve = json::array();
  for (const auto& p : fit.curve) curve.push_back(point(p));
  j["fit"] = {{"samples", sources},
              {"n", fit.n},
              {"eligible", fit.eligible},
              {"correct", fit.correct},
              {"correct_within", {options.correct_deg, options.correct_m}},
              {"feasible", fit.feasible},
              {"point", point(fit.point)},
              {"curve", curve}};
  return j.dump(2);
}

}  // namespace camreloc
