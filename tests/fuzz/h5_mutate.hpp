// Structure-aware fuzzing of the HDF5 readers (docs/reliability.md,
// "Sanitizers and fuzzing").
//
// Random bytes in an HDF5 file mostly test HDF5 itself, and HDF5 1.10.8 can
// crash on corrupt metadata (a SEGV in H5Literate on a damaged dense link
// table was the first thing byte-level fuzzing found): nothing a reader
// built on HDF5 can catch. So the fuzz input here is an edit script applied
// through the HDF5 API to one of the valid base files (recorded by
// run-tests.sh): each edit picks a dataset or attribute and
//   - pokes one element with a hostile value (NaN, ±inf, -1, 0, 2^31, 2^40,
//     2^62, 2^64 - 1, 1.4e298, the value x 1000, random bits),
//   - rewrites it with another type (int8 .. uint64, float32/64) or shape
//     (empty, one element, half, one more, 2-D),
//   - replaces a string (the scene's TOML text, format names, options JSON)
//     with bytes from the input, or
//   - deletes it.
// The edited file is valid HDF5 whose contents are hostile: what the
// project's readers must refuse with a one-line error. GRANULAR_FUZZ_RAW=1
// makes the input the file itself instead (byte-level, for long local runs
// that also exercise HDF5).
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <string>
#include <vector>

namespace granular::fuzz {

// Reads the input left to right; past its end every value is 0.
class Script {
 public:
  Script(const std::uint8_t* data, std::size_t size) : p_(data), n_(size) {}
  bool done() const { return at_ >= n_; }
  std::uint8_t u8() { return at_ < n_ ? p_[at_++] : 0; }
  std::uint64_t u64() {
    std::uint64_t v = 0;
    for (int k = 0; k < 8; ++k) v = (v << 8) | u8();
    return v;
  }
  std::string str(std::size_t max) {
    const std::size_t len = std::min<std::size_t>(u8() % (max + 1), n_ - std::min(at_, n_));
    std::string s(reinterpret_cast<const char*>(p_ + at_), len);
    at_ += len;
    return s;
  }

 private:
  const std::uint8_t* p_;
  std::size_t n_, at_ = 0;
};

// The base files: every regular file in $GRANULAR_FUZZ_BASE.
inline std::vector<std::vector<std::uint8_t>> load_bases() {
  std::vector<std::vector<std::uint8_t>> out;
  const char* dir = std::getenv("GRANULAR_FUZZ_BASE");
  if (dir == nullptr) return out;
  std::vector<std::filesystem::path> files;
  for (const auto& e : std::filesystem::directory_iterator(dir))
    if (e.is_regular_file()) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  for (const auto& f : files) {
    std::ifstream in(f, std::ios::binary);
    out.emplace_back(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  return out;
}

namespace detail {

struct Target {
  std::string object;  // path of the dataset, or of the object holding the attribute
  std::string attr;    // empty: the dataset itself
};

inline herr_t collect_attr(hid_t, const char* name, const H5A_info_t*, void* op) {
  auto* v = static_cast<std::vector<Target>*>(op);
  v->push_back({v->back().object, name});
  return 0;
}

inline herr_t collect(hid_t obj, const char* name, const H5O_info_t* info, void* op) {
  auto* v = static_cast<std::vector<Target>*>(op);
  const std::string path = std::string("/") + (std::strcmp(name, ".") == 0 ? "" : name);
  v->push_back({path, ""});
  const bool dataset = info->type == H5O_TYPE_DATASET;
  hid_t o = H5Oopen(obj, name, H5P_DEFAULT);
  if (o >= 0) {
    H5Aiterate2(o, H5_INDEX_NAME, H5_ITER_NATIVE, nullptr, collect_attr, op);
    H5Oclose(o);
  }
  if (!dataset) {  // groups are no target themselves, only their attributes
    auto it = std::find_if(v->begin(), v->end(), [&](const Target& t) { return t.object == path && t.attr.empty(); });
    if (it != v->end()) v->erase(it);
  }
  return 0;
}

// A value that readers of this kind of data should refuse or survive.
inline double hostile(Script& s, double was) {
  switch (s.u8() % 16) {
    case 0:
      return std::numeric_limits<double>::quiet_NaN();
    case 1:
      return std::numeric_limits<double>::infinity();
    case 2:
      return -std::numeric_limits<double>::infinity();
    case 3:
      return -1.0;
    case 4:
      return 0.0;
    case 5:
      return 2147483648.0;
    case 6:
      return 1099511627776.0;  // 2^40
    case 7:
      return 4611686018427387904.0;  // 2^62
    case 8:
      return 18446744073709551615.0;
    case 9:
      return 1.4e298;
    case 10:
      return was * 1000.0;
    case 11:
      return was + 1.0;
    case 12:
      return -was;
    case 13:
      return 1e-300;
    case 14:
      return std::numeric_limits<double>::max();
    default: {
      double d;
      const std::uint64_t bits = s.u64();
      std::memcpy(&d, &bits, sizeof d);
      return d;
    }
  }
}

inline hid_t pick_type(Script& s) {
  switch (s.u8() % 8) {
    case 0:
      return H5T_NATIVE_INT8;
    case 1:
      return H5T_NATIVE_UINT8;
    case 2:
      return H5T_NATIVE_INT32;
    case 3:
      return H5T_NATIVE_UINT32;
    case 4:
      return H5T_NATIVE_INT64;
    case 5:
      return H5T_NATIVE_UINT64;
    case 6:
      return H5T_NATIVE_FLOAT;
    default:
      return H5T_NATIVE_DOUBLE;
  }
}

// Numeric contents as doubles (HDF5 converts), at most 1 << 22 elements.
inline bool read_numbers(hid_t id, bool attr, std::vector<double>& v, std::vector<hsize_t>& dims) {
  hid_t space = attr ? H5Aget_space(id) : H5Dget_space(id);
  if (space < 0) return false;
  const int rank = H5Sget_simple_extent_ndims(space);
  dims.assign(static_cast<std::size_t>(std::max(rank, 0)), 0);
  if (rank > 0) H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  const hssize_t n = H5Sget_simple_extent_npoints(space);
  H5Sclose(space);
  if (n < 0 || n > (1 << 22)) return false;
  v.assign(static_cast<std::size_t>(n), 0.0);
  if (n == 0) return true;
  return (attr ? H5Aread(id, H5T_NATIVE_DOUBLE, v.data())
               : H5Dread(id, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data())) >= 0;
}

inline bool write_numbers(hid_t id, bool attr, const std::vector<double>& v) {
  if (v.empty()) return true;
  return (attr ? H5Awrite(id, H5T_NATIVE_DOUBLE, v.data())
               : H5Dwrite(id, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data())) >= 0;
}

// Replaces the target by a new one of another type and shape holding (what
// fits of) the same numbers.
inline void recreate(hid_t file, const Target& t, Script& s, std::vector<double> v, std::vector<hsize_t> dims) {
  const hid_t type = pick_type(s);
  const std::size_t n = v.size();
  std::vector<hsize_t> nd;
  switch (s.u8() % 6) {
    case 0:
      nd = {0};
      break;
    case 1:
      nd = {1};
      break;
    case 2:
      nd = {n / 2};
      break;
    case 3:
      nd = {n + 1};
      break;
    case 4:
      nd = {n, 2};
      break;  // 2-D
    default:
      nd = dims.empty() ? std::vector<hsize_t>{} : dims;
      break;  // same shape, new type
  }
  hsize_t total = 1;
  for (hsize_t d : nd) total *= d;
  v.resize(static_cast<std::size_t>(total), v.empty() ? 1.0 : v.back());
  const hid_t space =
      nd.empty() ? H5Screate(H5S_SCALAR) : H5Screate_simple(static_cast<int>(nd.size()), nd.data(), nullptr);
  if (t.attr.empty()) {
    if (H5Ldelete(file, t.object.c_str(), H5P_DEFAULT) >= 0) {
      const hid_t d = H5Dcreate2(file, t.object.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
      if (d >= 0) {
        write_numbers(d, false, v);
        H5Dclose(d);
      }
    }
  } else {
    const hid_t o = H5Oopen(file, t.object.c_str(), H5P_DEFAULT);
    if (o >= 0) {
      if (H5Adelete(o, t.attr.c_str()) >= 0) {
        const hid_t a = H5Acreate2(o, t.attr.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0) {
          write_numbers(a, true, v);
          H5Aclose(a);
        }
      }
      H5Oclose(o);
    }
  }
  H5Sclose(space);
}

// A string target (attribute or scalar dataset) set to text from the script,
// as a variable-length string.
inline void set_string(hid_t file, const Target& t, Script& s) {
  const std::string text = s.str(255);
  const hid_t str = H5Tcopy(H5T_C_S1);
  H5Tset_size(str, H5T_VARIABLE);
  const hid_t space = H5Screate(H5S_SCALAR);
  const char* c = text.c_str();
  if (t.attr.empty()) {
    if (H5Ldelete(file, t.object.c_str(), H5P_DEFAULT) >= 0) {
      const hid_t d = H5Dcreate2(file, t.object.c_str(), str, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
      if (d >= 0) {
        H5Dwrite(d, str, H5S_ALL, H5S_ALL, H5P_DEFAULT, &c);
        H5Dclose(d);
      }
    }
  } else {
    const hid_t o = H5Oopen(file, t.object.c_str(), H5P_DEFAULT);
    if (o >= 0) {
      if (H5Adelete(o, t.attr.c_str()) >= 0) {
        const hid_t a = H5Acreate2(o, t.attr.c_str(), str, space, H5P_DEFAULT, H5P_DEFAULT);
        if (a >= 0) {
          H5Awrite(a, str, &c);
          H5Aclose(a);
        }
      }
      H5Oclose(o);
    }
  }
  H5Sclose(space);
  H5Tclose(str);
}

inline void edit(hid_t file, const Target& t, Script& s) {
  const bool attr = !t.attr.empty();
  const hid_t o = attr ? H5Aopen_by_name(file, t.object.c_str(), t.attr.c_str(), H5P_DEFAULT, H5P_DEFAULT)
                       : H5Dopen2(file, t.object.c_str(), H5P_DEFAULT);
  if (o < 0) return;
  const hid_t type = attr ? H5Aget_type(o) : H5Dget_type(o);
  const H5T_class_t cls = H5Tget_class(type);
  H5Tclose(type);
  const std::uint8_t op = s.u8() % 8;
  if (op == 7) {  // delete
    attr ? H5Aclose(o) : H5Dclose(o);
    if (attr) {
      H5Adelete_by_name(file, t.object.c_str(), t.attr.c_str(), H5P_DEFAULT);
    } else {
      H5Ldelete(file, t.object.c_str(), H5P_DEFAULT);
    }
    return;
  }
  if (cls == H5T_STRING) {
    attr ? H5Aclose(o) : H5Dclose(o);
    set_string(file, t, s);
    return;
  }
  if (cls != H5T_INTEGER && cls != H5T_FLOAT) {
    attr ? H5Aclose(o) : H5Dclose(o);
    return;
  }
  std::vector<double> v;
  std::vector<hsize_t> dims;
  const bool ok = read_numbers(o, attr, v, dims);
  if (ok && op < 5 && !v.empty()) {  // poke one to three elements in place
    const int pokes = 1 + s.u8() % 3;
    for (int k = 0; k < pokes; ++k) {
      const std::size_t e = static_cast<std::size_t>(s.u64() % v.size());
      v[e] = hostile(s, v[e]);
    }
    write_numbers(o, attr, v);
  }
  attr ? H5Aclose(o) : H5Dclose(o);
  if (ok && op >= 5) recreate(file, t, s, std::move(v), std::move(dims));
}

}  // namespace detail

// Writes one base, edited by the script, to `path` (false if it does not
// open). The edits happen in memory (HDF5's core driver); closing writes the
// image with the superblock's open-for-writing flags cleared.
inline bool mutate(const std::vector<std::vector<std::uint8_t>>& bases, const std::uint8_t* data, std::size_t size,
                   const std::string& path) {
  if (bases.empty()) return false;
  Script s(data, size);
  const std::vector<std::uint8_t>& base = bases[s.u8() % bases.size()];
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(reinterpret_cast<const char*>(base.data()), static_cast<std::streamsize>(base.size()));
    if (!out) return false;
  }
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_fapl_core(fapl, 1 << 20, 1);
  const hid_t file = H5Fopen(path.c_str(), H5F_ACC_RDWR, fapl);
  H5Pclose(fapl);
  if (file < 0) return false;
  std::vector<detail::Target> targets;
  H5Ovisit2(file, H5_INDEX_NAME, H5_ITER_NATIVE, detail::collect, &targets, H5O_INFO_BASIC);
  const int edits = 1 + s.u8() % 4;
  for (int k = 0; k < edits && !targets.empty(); ++k) {
    const std::size_t pick = static_cast<std::size_t>(((std::uint64_t{s.u8()} << 8) | s.u8()) % targets.size());
    detail::edit(file, targets[pick], s);
  }
  return H5Fclose(file) >= 0;
}

}  // namespace granular::fuzz
