#include "apps/build_info.h"

#include <cstdlib>

#include "camreloc_git_commit.h"  // generated at build time: CAMRELOC_GIT_COMMIT
#include "map/render/renderer.h"
#ifdef CAMRELOC_HAVE_LEARNED
#include "localize/learned/learned_matcher.h"
#endif

namespace camreloc::cli {

std::vector<std::pair<std::string, std::string>> BuildInfo() {
#ifdef CAMRELOC_HAVE_LEARNED
  const std::string libtorch = LibTorchVersion();
#else
  const std::string libtorch = "none";
#endif
  const char* wait_policy = std::getenv("OMP_WAIT_POLICY");
  return {{"version", CAMRELOC_VERSION},
          {"git_commit", CAMRELOC_GIT_COMMIT},
          {"build_type", CAMRELOC_BUILD_TYPE},
          {"render_kernel", RenderKernelName(ResolveRenderKernel(RenderKernel::kAuto))},
          {"libtorch", libtorch},
          // The process's OpenMP wait policy (camreloc.cc sets PASSIVE unless given): timings
          // beside other busy processes depend on it.
          {"openmp_wait_policy", wait_policy ? wait_policy : "default"}};
}

std::string VersionText() {
  std::string text = "camreloc " + std::string(CAMRELOC_VERSION);
  for (const auto& [key, value] : BuildInfo()) text += "\n" + key + ": " + value;
  return text;
}

}  // namespace camreloc::cli
