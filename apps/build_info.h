// What built this camreloc: `camreloc --version` and the "camreloc" object of every result.json
// and summary.json, so that results can be traced to a build.
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace camreloc::cli {

// In this order: version (project version), git_commit (12 hex digits, "-dirty" when the
// checkout had uncommitted changes at build time, "unknown" outside a git checkout), build_type
// (CMAKE_BUILD_TYPE), render_kernel (the kernel RenderKernel::kAuto gives on this CPU: avx512,
// avx2 or scalar), libtorch (its version, "none" in a build without the learned matcher).
std::vector<std::pair<std::string, std::string>> BuildInfo();

// `camreloc --version`: "camreloc <version>", then one "<key>: <value>" line per BuildInfo field.
std::string VersionText();

}  // namespace camreloc::cli
