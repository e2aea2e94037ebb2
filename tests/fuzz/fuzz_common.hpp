// Shared by the libFuzzer targets (docs/reliability.md, "Sanitizers and fuzzing").
//
// A reader refuses bad input by throwing one of the project's error types,
// all std::runtime_error (SceneError, StreamError, ResultsFileError, the
// checkpoint's errors) or std::invalid_argument (ConfigError, MergeError):
// that is a pass. Anything else escaping a reader (std::bad_alloc,
// std::out_of_range, std::length_error, ...) is a finding: the target aborts
// so libFuzzer records the input. Crashes, sanitizer reports, allocations
// over -malloc_limit_mb and per-input time over -timeout are findings too.
#pragma once

#include <hdf5.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <stdexcept>
#include <string>
#include <typeinfo>
#include <vector>

#include "h5_mutate.hpp"

namespace granular::fuzz {

// The readers open files by path: each input is written to one file per
// process in $TMPDIR (or /tmp), overwritten by the next input.
inline std::string input_path(const char* name) {
  const char* dir = std::getenv("TMPDIR");
  return std::string(dir != nullptr && *dir != '\0' ? dir : "/tmp") + "/granular-fuzz-" + std::to_string(getpid()) +
         "-" + name;
}

inline void write_input(const std::string& path, const std::uint8_t* data, std::size_t size) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr || (size > 0 && std::fwrite(data, 1, size, f) != size) || std::fclose(f) != 0) {
    std::perror(path.c_str());
    std::abort();
  }
}

// The file a reader opens for this input: the input itself with
// GRANULAR_FUZZ_RAW=1, else one of the base files edited by the input
// (h5_mutate.hpp). false: nothing to read (the edits left no valid image).
inline bool prepare_file(const std::string& path, const std::uint8_t* data, std::size_t size) {
  static const bool raw =
      std::getenv("GRANULAR_FUZZ_RAW") != nullptr && std::string(std::getenv("GRANULAR_FUZZ_RAW")) == "1";
  static const std::vector<std::vector<std::uint8_t>> bases =
      raw ? std::vector<std::vector<std::uint8_t>>{} : load_bases();
  if (raw) {
    write_input(path, data, size);
    return true;
  }
  if (bases.empty()) {
    std::fprintf(stderr, "fuzz: set GRANULAR_FUZZ_BASE to a directory of valid files (or GRANULAR_FUZZ_RAW=1)\n");
    std::abort();
  }
  return mutate(bases, data, size, path);
}

// HDF5 prints its error stack for every bad file; the tools turn it off the same way.
inline void quiet_hdf5() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

// Runs one input through a reader: the project's refusals pass, anything else aborts.
template <class F>
void refusals_only(F&& read) {
  try {
    read();
  } catch (const std::runtime_error&) {
  } catch (const std::invalid_argument&) {
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: a reader let %s escape: %s\n", typeid(e).name(), e.what());
    std::abort();
  }
}

}  // namespace granular::fuzz
