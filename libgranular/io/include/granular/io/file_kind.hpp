// granular::io — what kind of granular file a path holds, so that every
// command, given the wrong kind, says what the file is and what to run on it
// ("run.h5: this is an event stream, not a results file: run `granular
// estimate run.h5 ...`") instead of only "not a results file".
//
// The kinds are told by their markers (docs/format.md): a stream by
// /h5md/modules/granular_events, a checkpoint and a results file by the root
// attribute `format` ("granular-checkpoint", "granular-results").
#pragma once

#include <stdexcept>
#include <string>

namespace granular::io {

enum class FileKind {
  kMissing,     // no such file
  kNotHdf5,     // not an HDF5 file (or truncated, or unreadable)
  kStream,      // an event stream (granular run --record)
  kCheckpoint,  // a checkpoint (granular run --checkpoint)
  kResults,     // a results file (--estimators ... --out)
  kOther,       // an HDF5 file of no granular kind
  kScene,       // a scene file (TOML): never returned by file_kind, only wanted
};

// "an event stream", "a checkpoint", "a results file", "an HDF5 file of no granular kind", ...
const char* kind_name(FileKind kind);

// The kind of the file at `path`; never throws (an unreadable file is kNotHdf5).
FileKind file_kind(const std::string& path);

// "" when `have` is `want`, or when `have` is no granular kind (missing,
// not HDF5, foreign: the reader's own message is more precise). Otherwise the
// one-line message "PATH: this is HAVE, not WANT: what to run on it".
std::string wrong_kind_message(const std::string& path, FileKind have, FileKind want);

class FileKindError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Throws FileKindError(wrong_kind_message(...)) when the file is another
// granular kind than `want`.
void require_kind(const std::string& path, FileKind want);

}  // namespace granular::io
