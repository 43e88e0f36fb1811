// Crash-safe file replacement shared by every writer: the bytes go to a sibling temporary file
// that is renamed over the target, so readers see the old file or the new one, never a part.
#pragma once

#include <string>

namespace camreloc {

// Throws std::runtime_error naming `path` when the file cannot be written or moved into place
// (the temporary file is removed then).
void WriteFileAtomic(const std::string& path, const std::string& bytes);

}  // namespace camreloc
