// granular::io — telling a file's kind (granular/io/file_kind.hpp).
#include "granular/io/file_kind.hpp"

#include <hdf5.h>

#include <filesystem>

#include "h5.hpp"

namespace granular::io {

const char* kind_name(FileKind kind) {
  switch (kind) {
    case FileKind::kMissing:
      return "a missing file";
    case FileKind::kNotHdf5:
      return "not an HDF5 file";
    case FileKind::kStream:
      return "an event stream";
    case FileKind::kCheckpoint:
      return "a checkpoint";
    case FileKind::kResults:
      return "a results file";
    case FileKind::kOther:
      return "an HDF5 file of no granular kind";
    case FileKind::kScene:
      return "a scene file (TOML)";
  }
  return "an unknown file";
}

FileKind file_kind(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) return FileKind::kMissing;
  const detail::Silence quiet;
  // A stream being written, or whose writer was killed, opens only for SWMR reading.
  hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) f = H5Fopen(path.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, H5P_DEFAULT);
  if (f < 0) return FileKind::kNotHdf5;
  const detail::Handle file(f, H5Fclose);
  switch (detail::kind_of(file.get())) {
    case detail::Kind::kStream:
      return FileKind::kStream;
    case detail::Kind::kCheckpoint:
      return FileKind::kCheckpoint;
    case detail::Kind::kResults:
      return FileKind::kResults;
    case detail::Kind::kOther:
      break;
  }
  return FileKind::kOther;
}

std::string wrong_kind_message(const std::string& path, FileKind have, FileKind want) {
  if (have == want || have == FileKind::kMissing || have == FileKind::kNotHdf5 || have == FileKind::kOther) return "";
  std::string what = path + ": this is " + kind_name(have) + ", not " + kind_name(want) + ": ";
  switch (have) {
    case FileKind::kStream:
      if (want == FileKind::kScene)
        return what + "`granular replay` and `granular estimate` read it (its scene is stored in it, /scene)";
      return what + (want == FileKind::kResults
                         ? "run `granular estimate " + path + " --estimators NAMES --out RESULTS.h5` to measure on it"
                         : "`granular replay` and `granular estimate` read it");
    case FileKind::kCheckpoint:
      if (want == FileKind::kScene) return what + "`granular run --resume " + path + "` continues the run it holds";
      return what +
             (want == FileKind::kResults
                  ? "run `granular run --resume " + path +
                        " --estimators NAMES --out RESULTS.h5` to continue the run and measure"
                  : "`granular run --resume " + path + "` continues the run (add --record STREAM.h5 to record it)");
    case FileKind::kResults:
      return what + "`granular fit`, `granular report`, `granular merge` and `granular plan` read it";
    default:
      return "";
  }
}

void require_kind(const std::string& path, FileKind want) {
  const std::string m = wrong_kind_message(path, file_kind(path), want);
  if (!m.empty()) throw FileKindError(m);
}

}  // namespace granular::io
