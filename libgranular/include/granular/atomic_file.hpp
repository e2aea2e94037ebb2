// granular — writing a file so that what exists is never lost.
//
// Every file the tools write (results, checkpoints, summaries, fit and plan
// JSON, tradeoff tables) goes through replace_file: the bytes go to PATH.tmp,
// every step is checked (each write, fsync, close), and only then is PATH.tmp
// renamed over PATH (and the directory synced, so the rename itself is on
// disk). A failure at any step removes PATH.tmp, leaves PATH exactly as it was
// (or absent), and throws FileWriteError whose what() is one line
// "PATH: cause", the cause being the system's (e.g. "no space left on
// device"). docs/reliability.md states the guarantee and its tests.
#pragma once

#include <stdexcept>
#include <string>
#include <string_view>

namespace granular {

// A file could not be written; what() is "PATH: cause" (one line).
class FileWriteError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Replaces PATH by `bytes` atomically (see above). Throws FileWriteError.
void replace_file(const std::string& path, std::string_view bytes);

// The temporary replace_file writes to: PATH + ".tmp".
std::string temporary_path(const std::string& path);

// "no space left on device": strerror(errnum) with a lower-case first letter,
// for messages of the form "PATH: cause".
std::string error_text(int errnum);

}  // namespace granular
