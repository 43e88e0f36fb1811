// camreloc verdict fit | score: calibrate the localizer's verdict on eval samples with ground truth
// (localize/eval/verdict_fit.h), and score a calibration on other samples.
#include <fstream>
#include <iostream>
#include <sstream>

#include "apps/cli_common.h"
#include "localize/eval/verdict_fit.h"
#include "map/io/atomic_file.h"
#ifdef CAMRELOC_HAVE_LEARNED
#include "localize/learned/learned_matcher.h"
#endif

namespace camreloc::cli {
namespace {

struct VerdictArgs {
  std::vector<std::string> evals;
  std::string out, verdict, weights, finished_by;
  VerdictFitOptions options;
};

std::vector<VerdictSample> ReadAll(const VerdictArgs& args) {
  std::vector<VerdictSample> samples;
  for (const std::string& path : args.evals) {
    const std::vector<VerdictSample> some = ReadVerdictSamples(path, args.options);
    samples.insert(samples.end(), some.begin(), some.end());
  }
  return samples;
}

std::string PointLine(const VerdictOperatingPoint& p) {
  char buf[160];
  std::snprintf(buf, sizeof(buf), "accepted %d, correct %d, precision %.3f, recall %.3f",
                p.accepted, p.correct_accepted, p.precision, p.recall);
  return buf;
}

void Fit(const VerdictArgs& args, const GlobalOptions& global) {
  const std::vector<VerdictSample> samples = ReadAll(args);
  const VerdictFit fit = FitVerdict(samples, args.options);
  WriteFileAtomic(args.out, VerdictFitToJson(fit, args.options, args.evals) + "\n");
  for (const VerdictOperatingPoint& p : fit.curve)
    Info(global, "  target " + std::to_string(p.min_precision) + ": " + PointLine(p));
  std::cout << "verdict fit on " << fit.eligible << " estimates (" << fit.correct << " correct) of "
            << fit.n << " samples: "
            << (fit.feasible ? "" : "no setting reaches the precision; rejects all: ")
            << PointLine(fit.point) << " -> " << args.out << std::endl;
}

void Score(const VerdictArgs& args) {
  const VerdictOptions verdict = ReadVerdictFile(args.verdict);
  const VerdictOperatingPoint p = Evaluate(verdict, ReadAll(args));
  std::cout << "verdict " << args.verdict << ": " << PointLine(p) << std::endl;
}

#ifdef CAMRELOC_HAVE_LEARNED
void Attach(const VerdictArgs& args) {
  std::ifstream in(args.verdict);
  if (!in) throw std::runtime_error(args.verdict + ": cannot read verdict file");
  std::stringstream text;
  text << in.rdbuf();
  AttachVerdict(args.weights, text.str(), args.verdict, args.out, args.finished_by);
  std::cout << args.out << ": " << args.weights << " with the verdict of " << args.verdict
            << std::endl;
}
#endif

void AddCommon(CLI::App* cmd, VerdictArgs* args) {
  cmd->add_option("--eval", args->evals,
                  "summary.json of an eval run with --verdict permissive (repeatable)")
      ->required();
  cmd->add_option("--correct-deg", args->options.correct_deg, "A correct estimate: rotation below")
      ->capture_default_str();
  cmd->add_option("--correct-m", args->options.correct_m, "and translation below")
      ->capture_default_str();
  cmd->add_option("--final-matcher", args->options.final_matcher,
                  "Only the samples whose estimate this matcher gave (a cascade's finishing "
                  "matcher, or the first one's own estimates); default: all");
}

}  // namespace

void AddVerdictCommands(CLI::App& app, const GlobalOptions& global) {
  CLI::App* verdict = app.add_subcommand("verdict", "Calibrate the localizer's verdict");
  verdict->require_subcommand(1);
  auto fit = std::make_shared<VerdictArgs>();
  CLI::App* f = verdict->add_subcommand(
      "fit", "Thresholds accepting the most correct estimates at a success precision");
  AddCommon(f, fit.get());
  f->add_option("--verify-yaw", fit->options.base.verify_yaw_deg,
                "The reproduction's start offsets the eval measured with (its --finish-verdict or "
                "--verdict file's verify_yaw_deg), written into the fitted verdict")
      ->capture_default_str();
  f->add_option("--verify-shift", fit->options.base.verify_shift_m, "Same, verify_shift_m")
      ->capture_default_str();
  f->add_option("--verify-forward", fit->options.base.verify_forward_m,
                "Same, verify_forward_m (0: no starts along the view)")
      ->capture_default_str();
  f->add_option("--verify-lateral", fit->options.base.verify_lateral_m,
                "Same, verify_lateral_m (0: no sideways starts)")
      ->capture_default_str();
  f->add_option("--min-precision", fit->options.min_precision,
                "Required precision, counted as if one more accepted estimate were wrong")
      ->capture_default_str();
  f->add_option("--out", fit->out, "Verdict file (JSON; --verdict FILE of eval and localize)")
      ->required();
  f->callback([fit, &global] { Fit(*fit, global); });
  auto score = std::make_shared<VerdictArgs>();
  CLI::App* s = verdict->add_subcommand("score", "Precision and recall of a verdict file");
  AddCommon(s, score.get());
  s->add_option("--verdict", score->verdict, "Verdict file")->required();
  s->callback([score] { Score(*score); });
#ifdef CAMRELOC_HAVE_LEARNED
  auto attach = std::make_shared<VerdictArgs>();
  CLI::App* a = verdict->add_subcommand(
      "attach",
      "Learned weights carrying a verdict file (metadata.verdict): their default verdict");
  a->add_option("--weights", attach->weights, "Learned weights")->required();
  a->add_option("--verdict", attach->verdict, "Verdict file")->required();
  a->add_option("--out", attach->out, "Output weights")->required();
  a->add_option(
      "--finished-by", attach->finished_by,
      "The verdict judges estimates this matcher finished (e.g. dense); the weights "
      "then recommend it as the finishing matcher (--finish auto). 'dense+prior': the "
      "verdict for queries with known prior tilt and height (--prior-tilt-sigma, "
      "--prior-height-sigma; eval's default); '+map' last (dense+map, "
      "dense+prior+map): for queries in a map built from other scans (--map); '+sparse' last "
      "(dense+sparse, dense+prior+sparse): for queries in a sparse LiDAR's own scan "
      "(rings 0.6 deg apart or more)");
  a->callback([attach] { Attach(*attach); });
#endif
}

}  // namespace camreloc::cli
