// libFuzzer harness of fuzz::Pcd (tests/fuzz/fuzz_targets.h).
#include "tests/fuzz/fuzz_targets.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  camreloc::fuzz::Pcd(data, size);
  return 0;
}
