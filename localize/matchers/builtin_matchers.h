// The matchers camreloc::localize registers itself (dense, sift). Private: the registry of
// localize/matcher.cc seeds itself with them.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "localize/matcher.h"

namespace camreloc {

std::vector<std::pair<std::string, RegisteredMatcherType>> BuiltinMatcherTypes();

}  // namespace camreloc
