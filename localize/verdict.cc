#include "localize/verdict.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <sstream>
#include <stdexcept>

namespace camreloc {
namespace {

std::string Num(double x) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.3g", x);
  return buf;
}

// The JSON fields, each with its member: one list for reading, writing and the tests' round trip.
template <typename F>
void ForEachField(VerdictOptions& o, F&& f) {
  f("min_inliers", o.min_inliers);
  f("min_inlier_ratio", o.min_inlier_ratio);
  f("min_spread", o.min_spread);
  f("max_sigma_rotation_deg", o.max_sigma_rotation_deg);
  f("max_sigma_translation_m", o.max_sigma_translation_m);
  f("max_step_deg", o.max_step_deg);
  f("max_step_m", o.max_step_m);
  f("verify", o.verify);
  f("verify_yaw_deg", o.verify_yaw_deg);
  f("verify_shift_m", o.verify_shift_m);
  f("verify_tolerance_deg", o.verify_tolerance_deg);
  f("verify_tolerance_m", o.verify_tolerance_m);
  f("verify_forward_m", o.verify_forward_m);
  f("verify_forward_switch_ratio", o.verify_forward_switch_ratio);
  f("verify_lateral_m", o.verify_lateral_m);
  f("verify_screen_ratio", o.verify_screen_ratio);
}

}  // namespace

VerdictOptions VerdictOptions::Permissive() {
  VerdictOptions o;
  constexpr double kOpen = std::numeric_limits<double>::infinity();
  o.min_inliers = 4;
  o.min_inlier_ratio = 0.0;
  o.min_spread = 0.0;
  o.max_sigma_rotation_deg = o.max_sigma_translation_m = kOpen;
  o.max_step_deg = o.max_step_m = kOpen;
  o.verify_tolerance_deg = o.verify_tolerance_m = kOpen;
  o.source = "permissive";
  return o;
}

void VerdictOptions::Check() const {
  const auto fail = [](const std::string& field, const std::string& what) {
    throw std::invalid_argument("VerdictOptions." + field + " " + what);
  };
  if (min_inliers < 4) fail("min_inliers", "must be >= 4");
  if (!(min_inlier_ratio >= 0 && min_inlier_ratio <= 1))
    fail("min_inlier_ratio", "must be in [0, 1]");
  if (!(min_spread >= 0 && min_spread <= 1)) fail("min_spread", "must be in [0, 1]");
  if (!(max_sigma_rotation_deg > 0) || !(max_sigma_translation_m > 0))
    fail("max_sigma_*", "must be > 0");
  if (!(max_step_deg > 0) || !(max_step_m > 0)) fail("max_step_*", "must be > 0");
  if (!std::isfinite(verify_yaw_deg) || !std::isfinite(verify_shift_m))
    fail("verify_yaw_deg / verify_shift_m", "must be finite");
  if (!(verify_tolerance_deg > 0) || !(verify_tolerance_m > 0))
    fail("verify_tolerance_*", "must be > 0");
  if (!(verify_forward_m >= 0) || !std::isfinite(verify_forward_m))
    fail("verify_forward_m", "must be finite and >= 0");
  if (!(verify_lateral_m >= 0) || !std::isfinite(verify_lateral_m))
    fail("verify_lateral_m", "must be finite and >= 0");
  if (!(verify_screen_ratio >= 0) || !std::isfinite(verify_screen_ratio))
    fail("verify_screen_ratio", "must be finite and >= 0");
  if (!(verify_forward_switch_ratio >= 1)) fail("verify_forward_switch_ratio", "must be >= 1");
}

std::string SupportFailure(const VerdictOptions& o, const VerdictFeatures& f) {
  const double ratio = f.matches > 0 ? static_cast<double>(f.inliers) / f.matches : 0.0;
  if (o.min_inliers == VerdictOptions::kAcceptsNothing) {
    return "this verdict accepts no estimate (its calibration found no setting at the required "
           "precision)";
  }
  if (f.inliers < o.min_inliers) return "too few inliers (" + std::to_string(f.inliers) + ")";
  if (ratio < o.min_inlier_ratio) return "inlier ratio too low (" + Num(ratio) + ")";
  if (f.spread < o.min_spread)
    return "inliers cover too little of the image (" + Num(f.spread) + ")";
  if (!(f.sigma_rotation_deg <= o.max_sigma_rotation_deg) ||
      !(f.sigma_translation_m <= o.max_sigma_translation_m)) {
    return "pose too uncertain (sigma " + Num(f.sigma_rotation_deg) + " deg / " +
           Num(f.sigma_translation_m) + " m)";
  }
  if (!(f.step_deg <= o.max_step_deg) || !(f.step_m <= o.max_step_m)) {
    return "did not converge (last update " + Num(f.step_deg) + " deg / " + Num(f.step_m) + " m)";
  }
  return "";
}

std::string ReproductionFailure(const VerdictOptions& o, const VerdictFeatures& f) {
  if (!o.verify) return "";
  if (std::isnan(f.reproduction_deg) || std::isnan(f.reproduction_m))
    return "not reproduced (the check did not run)";
  if (std::isinf(f.reproduction_deg) || std::isinf(f.reproduction_m))
    return "not reproduced from a perturbed start (no pose verified)";
  if (f.reproduction_deg > o.verify_tolerance_deg || f.reproduction_m > o.verify_tolerance_m) {
    return "not reproduced from a perturbed start (" + Num(f.reproduction_deg) + " deg / " +
           Num(f.reproduction_m) + " m apart): yaw and sideways shift are not separated";
  }
  return "";
}

bool Accepts(const VerdictOptions& o, const VerdictFeatures& f) {
  return SupportFailure(o, f).empty() && ReproductionFailure(o, f).empty();
}

VerdictOptions VerdictFromJson(const std::string& text, const std::string& origin) {
  const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object())
    throw std::runtime_error(origin + ": verdict is not a JSON object");
  VerdictOptions o;
  ForEachField(o, [&](const char* name, auto& member) {
    if (!j.contains(name)) return;
    const nlohmann::json& v = j[name];
    using T = std::decay_t<decltype(member)>;
    const bool ok = std::is_same_v<T, bool> ? v.is_boolean()
                    : std::is_integral_v<T> ? v.is_number_integer()
                                            : v.is_number() || v.is_null();
    if (!ok) throw std::runtime_error(origin + ": verdict field '" + name + "' has the wrong type");
    // null stands for an open gate (JSON has no infinity).
    if constexpr (std::is_floating_point_v<T>) {
      member = v.is_null() ? std::numeric_limits<double>::infinity() : v.get<double>();
    } else {
      member = v.get<T>();
    }
  });
  o.source = origin;
  try {
    o.Check();
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error(origin + ": " + e.what());
  }
  return o;
}

std::string VerdictToJson(const VerdictOptions& options) {
  VerdictOptions o = options;
  nlohmann::json j = nlohmann::json::object();
  ForEachField(o, [&](const char* name, auto& member) {
    using T = std::decay_t<decltype(member)>;
    if constexpr (std::is_floating_point_v<T>) {
      if (std::isinf(member)) {
        j[name] = nullptr;
        return;
      }
    }
    j[name] = member;
  });
  return j.dump(2);
}

VerdictOptions ReadVerdictFile(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot read verdict file");
  std::stringstream text;
  text << in.rdbuf();
  return VerdictFromJson(text.str(), path);
}

}  // namespace camreloc
