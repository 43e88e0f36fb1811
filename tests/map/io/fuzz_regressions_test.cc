// Replays the inputs the fuzz harnesses found (tests/map/io/fuzz_regressions/<harness>/*) through
// the same targets (tests/fuzz/fuzz_targets.h): each must fail cleanly or load, never crash or
// throw anything but an error naming the file. Under CAMRELOC_SANITIZE the sanitizers check too.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "fuzz/fuzz_targets.h"
#include "test_support.h"

namespace camreloc {
namespace {

namespace fs = std::filesystem;

TEST(FuzzRegressions, EveryFoundInputFailsCleanly) {
  const fs::path root = fs::path(CAMRELOC_SOURCE_DIR) / "tests/map/io/fuzz_regressions";
  int replayed = 0;
  for (const auto& [name, target] : fuzz::Targets()) {
    if (!fs::is_directory(root / name)) continue;
    for (const auto& entry : fs::directory_iterator(root / name)) {
      SCOPED_TRACE(entry.path().string());
      std::ifstream in(entry.path(), std::ios::binary);
      const std::vector<char> bytes((std::istreambuf_iterator<char>(in)),
                                    std::istreambuf_iterator<char>());
      EXPECT_NO_THROW(target(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()));
      ++replayed;
    }
  }
  EXPECT_GT(replayed, 0) << "no input under " << root;
}

}  // namespace
}  // namespace camreloc
