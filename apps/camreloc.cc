// camreloc: localize camera images in LiDAR intensity maps. Each subcommand lives in cmd_*.cc.
#include <omp.h>
#include <unistd.h>

#include <cstdlib>
#include <exception>
#include <iostream>

#include "apps/build_info.h"
#include "apps/cli_common.h"
#include "apps/process_setup.h"
#ifdef CAMRELOC_HAVE_LEARNED
#include "localize/learned/learned_matcher.h"
#endif

namespace {

// OpenMP threads (the renderer, LibTorch, OpenBLAS) busy-wait at their barriers by default. Beside
// another busy process on the same cores a waiting thread burns the time slice of the one it
// waits for: measured on 2 cores beside a training run, a learned query took 18 s instead of
// 1.75 s (kitti_object_kuixu3, README "Benchmarks"). Passive waiting costs nothing measurable
// alone. libgomp reads OMP_WAIT_POLICY when it is loaded, before main, so the process runs itself
// again with it set, unless the caller set it (any value is kept).
void PassiveOpenMpWaits(char** argv) {
  if (std::getenv("OMP_WAIT_POLICY") != nullptr) return;
  if (setenv("OMP_WAIT_POLICY", "PASSIVE", 1) != 0) return;
  execv("/proc/self/exe", argv);  // returns only on failure: go on with the default policy
}

// Every subcommand's --help names the global options (they are the root app's).
void FooterOnEverySubcommand(CLI::App& app, const std::string& footer) {
  for (CLI::App* sub : app.get_subcommands({})) {
    sub->footer(footer);
    FooterOnEverySubcommand(*sub, footer);
  }
}

}  // namespace

int main(int argc, char** argv) {
  using namespace camreloc::cli;
  PassiveOpenMpWaits(argv);
  KeepFreedMemory();
  CLI::App app{"camreloc: camera localization in LiDAR intensity maps"};
  app.require_subcommand(1);
  // Options a subcommand does not know fall through to the root app: the global options are
  // accepted on either side of the subcommand (`camreloc -q eval ...`, `camreloc eval ... -q`).
  app.fallthrough();
  app.set_version_flag("--version", VersionText,
                       "Version, git commit, build type, render kernel of this CPU, LibTorch");
  GlobalOptions global;
  global.command_line = ShellCommandLine(argc, argv);
  app.add_flag("-q,--quiet", global.quiet, "No progress output on stderr");
  app.add_option("-j,--threads", global.num_threads, "Worker threads (OpenMP and LibTorch)")
      ->check(CLI::Range(1, 256))
      ->capture_default_str();
#ifdef CAMRELOC_HAVE_LEARNED
  camreloc::RegisterLearnedMatcher();
#endif
  app.parse_complete_callback([&] {
    omp_set_num_threads(global.num_threads);
#ifdef CAMRELOC_HAVE_LEARNED
    camreloc::SetLearnedMatcherThreads(global.num_threads);
#endif
  });
  AddMapCommands(app, global);
  AddRenderCommand(app, global);
  AddSynthCommand(app, global);
  AddLocalizeCommand(app, global);
  AddEvalCommand(app, global);
  AddMergeCommand(app, global);
  AddPairsCommand(app, global);
  AddTrainPlotCommand(app, global);
  AddVerdictCommands(app, global);
  AddCalibrateCommand(app, global);
  AddTrackCommand(app, global);
  AddSurveyCommand(app, global);
  FooterOnEverySubcommand(
      app,
      "Global options, before or after the subcommand: -q,--quiet (no progress on stderr), "
      "-j,--threads N (worker threads, default 2); camreloc --version.");
  try {
    app.parse(argc, argv);
  } catch (const CLI::RuntimeError& e) {
    return e.get_exit_code();  // the command already said why
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {
    std::cerr << "camreloc: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
