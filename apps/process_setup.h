// Process-wide settings the command-line programs (and the benchmarks) make before any work.
#pragma once

#ifdef __GLIBC__
#include <malloc.h>
#endif

namespace camreloc::cli {

// Rendering, matching and the network allocate and free image-sized buffers many times per
// query; with glibc's defaults many of them are fresh mappings, and on VMs a page fault per fresh
// page then dominates the run time. Keep freed memory in the process instead.
inline void KeepFreedMemory() {
#ifdef __GLIBC__
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
#endif
}

}  // namespace camreloc::cli
