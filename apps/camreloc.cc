// camreloc: localize camera images in LiDAR intensity maps. Each subcommand lives in cmd_*.cc.
#include <malloc.h>
#include <omp.h>

#include <exception>
#include <iostream>

#include "apps/cli_common.h"
#ifdef CAMRELOC_HAVE_LEARNED
#include "localize/learned/learned_matcher.h"
#endif

namespace {

// Rendering and matching allocate and free image-sized buffers many times per query; on VMs a page
// fault per fresh page then dominates the run time. Keep freed memory in the process instead.
void KeepFreedMemory() {
#ifdef __GLIBC__
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
#endif
}

}  // namespace

int main(int argc, char** argv) {
  using namespace camreloc::cli;
  KeepFreedMemory();
  CLI::App app{"camreloc: camera localization in LiDAR intensity maps"};
  app.require_subcommand(1);
  GlobalOptions global;
  app.add_flag("-q,--quiet", global.quiet, "No progress output on stderr");
  app.add_option("-j,--threads", global.num_threads, "Worker threads")->check(CLI::Range(1, 256));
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
  AddPairsCommand(app, global);
  AddTrainPlotCommand(app, global);
  AddVerdictCommands(app, global);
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
