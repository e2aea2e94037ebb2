// granular::io — the one small HDF5 layer under streams, checkpoints and
// results files (private to the io library; docs/format.md, "Encodings").
//
//   Handle     owns one HDF5 identifier and closes it with the right function
//   Silence    turns HDF5's own error printing off in a scope and restores the
//              previous setting on exit (every failure is reported by us, in
//              one line "WHERE: what is wrong")
//   attributes one integer encoding: every integer attribute is written as
//              unsigned 64-bit little-endian (H5T_STD_U64LE); readers accept
//              any integer type (results files before format 1.1 used
//              int64) and refuse a negative value, naming the attribute
//   strings    one string type: variable-length UTF-8 (what h5py writes for
//              a Python str and returns as str); readers accept fixed-length
//              strings too (streams and checkpoints before results format 2.0)
//   values     text that is a number, a list of numbers or a boolean stored
//              as that type (/run attributes, estimator options), read back
//              as text; string-valued attributes of older files read alike
//   h5md       the /h5md group (H5MD 1.1: version, author, creator) shared
//              by streams and results files
//   kinds      what kind of granular file an open file is (stream,
//              checkpoint, results file), for messages that name it
//   datasets   typed reads check the stored class (integer / float), the rank
//              and the length, and refuse a size that cannot fit before
//              allocating, naming the dataset
//   scene      every Scene field as one attribute of a group, one list for
//              both directions; reading validates the scene
//   images     files are built in memory and written by replace_file, and
//              read from a path or from bytes in memory alike
//
// Every function throws std::runtime_error("WHERE: ...").
#pragma once

#include <hdf5.h>

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "granular/scene.hpp"

namespace granular::detail {

[[noreturn]] void fail(const std::string& where, const std::string& what);

// Owns one HDF5 identifier; closes it with the function given.
class Handle {
 public:
  Handle() = default;
  Handle(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {}
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle(Handle&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = -1; }
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) {
      reset();
      id_ = o.id_;
      close_ = o.close_;
      o.id_ = -1;
    }
    return *this;
  }
  ~Handle() { reset(); }
  void reset() {
    if (id_ >= 0 && close_ != nullptr) close_(id_);
    id_ = -1;
  }
  // Closes now and reports whether closing succeeded (files: the last write).
  bool close() {
    if (id_ < 0 || close_ == nullptr) return true;
    const hid_t id = id_;
    id_ = -1;
    return close_(id) >= 0;
  }
  hid_t get() const { return id_; }
  bool ok() const { return id_ >= 0; }

 private:
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

// HDF5's automatic error printing off while in scope; the previous handler
// (whatever the application set) is restored on exit.
class Silence {
 public:
  Silence();
  ~Silence();
  Silence(const Silence&) = delete;
  Silence& operator=(const Silence&) = delete;

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

// --- attributes ----------------------------------------------------------------
bool has_attr(hid_t loc, const char* name);
void write_attr_double(hid_t loc, const char* name, double v, const std::string& where);
void write_attr_u64(hid_t loc, const char* name, std::uint64_t v, const std::string& where);
void write_attr_string(hid_t loc, const char* name, const std::string& v, const std::string& where);
double read_attr_double(hid_t loc, const char* name, const std::string& where);
std::uint64_t read_attr_u64(hid_t loc, const char* name, const std::string& where);
std::string read_attr_string(hid_t loc, const char* name, const std::string& where);
std::vector<std::string> attr_names(hid_t loc);
// A one-dimensional attribute of strings (e.g. a dataset's `dims`), and its reader.
void write_attr_strings(hid_t loc, const char* name, const std::vector<std::string>& v, const std::string& where);
std::vector<std::string> read_attr_strings(hid_t loc, const char* name, const std::string& where);

// --- typed values ------------------------------------------------------------------
// What type a value given as text is stored with (docs/format.md, "Encodings"):
//   "true" / "false"                          bool (h5py's enum: numpy.bool_)
//   an integer without leading zeros          int64 (uint64 above int64's range)
//   a decimal with '.' or an exponent         float64 (finite only)
//   two or more of these, comma-separated     a 1-D array: int64 if every item is
//                                             an integer, else float64
//   anything else (the empty text included)   a string
// read_attr_text turns any of these (and any string) back into text: integers
// in decimal, floats in the shortest form that reads back to the same double,
// arrays joined with ','. So text -> attribute -> text keeps every number's
// value (and integers', booleans' and strings' text exactly).
enum class ValueType { kString, kBool, kInt, kUInt, kFloat, kIntList, kFloatList };
ValueType value_type(std::string_view text);
void write_attr_value(hid_t loc, const char* name, const std::string& text, const std::string& where);
// `text` stored as `type` (a float given as digits is stored as a double; an
// empty list as the empty string); text that is not of `type` is refused.
void write_attr_typed(hid_t loc, const char* name, const std::string& text, ValueType type, const std::string& where);
std::string read_attr_text(hid_t loc, const char* name, const std::string& where);
// The shortest text that reads back to v (std::to_chars); integers in decimal.
std::string number_text(double v);

// --- H5MD -----------------------------------------------------------------------
// /h5md with version = [1, 1], author/name and creator/name, version (the
// program and its version): the part of H5MD 1.1 every granular file that
// carries it shares. Returns the group (streams add their module to it).
Handle write_h5md(hid_t file, const std::string& author, const std::string& where);
// $USER, else "unknown".
std::string default_author();

// --- file kinds -----------------------------------------------------------------
enum class Kind { kStream, kCheckpoint, kResults, kOther };
// From the open file's markers: /h5md/modules/granular_events (stream), the
// root attribute format = "granular-checkpoint" or "granular-results".
Kind kind_of(hid_t file);

// --- groups and datasets ---------------------------------------------------------
Handle create_group(hid_t loc, const char* name, const std::string& where, bool track_order = false);
Handle open_group(hid_t loc, const char* name, const std::string& where);
std::vector<std::string> link_names(hid_t group);  // creation order where tracked, else by name

template <typename T>
void write_vector(hid_t loc, const char* name, const std::vector<T>& v, const std::string& where);
// A one-dimensional dataset of exactly `expect` values of T's class.
template <typename T>
std::vector<T> read_vector(hid_t loc, const char* name, std::size_t expect, const std::string& where);

// The largest number of bytes a dataset of the open file may decode to: a
// deflated chunk expands at most 1032-fold (RFC 1951's longest match per
// code), so data larger than 1032 times the file cannot be stored in it.
std::uint64_t max_decoded_bytes(hid_t file);
// The dataset's extent, refused (naming the dataset) when its element count
// overflows or its bytes exceed max_decoded_bytes.
std::vector<hsize_t> checked_extent(hid_t dataset, std::size_t element_size, const std::string& where);

// --- the scene -------------------------------------------------------------------
// /scene: every Scene field as an attribute, plus the TOML text. Reading
// validates the scene ("WHERE: stored scene is invalid: ...").
void write_scene_attrs(hid_t group, const Scene& scene, const std::string& where);
Scene read_scene_attrs(hid_t group, const std::string& where);

// --- files in memory -----------------------------------------------------------
// A new file in memory (HDF5's core driver, no backing store).
Handle create_memory_file(const std::string& where, bool track_order = false);
// The file's bytes (flushes first); closes the file, checking the close.
std::vector<char> take_image(Handle& file, const std::string& where);
// Opens a file read-only from bytes in memory (the bytes must outlive it).
Handle open_image(std::string_view bytes, const std::string& where);

// FNV-1a (64-bit) over bytes, chained from `h`: the integrity checksum of
// checkpoints and of a stream's initial state (docs/format.md).
inline constexpr std::uint64_t kFnvOffset = 0xcbf29ce484222325ull;
inline std::uint64_t fnv1a(const void* data, std::size_t n, std::uint64_t h = kFnvOffset) {
  const auto* p = static_cast<const unsigned char*>(data);
  for (std::size_t i = 0; i < n; ++i) {
    h ^= p[i];
    h *= 0x100000001b3ull;
  }
  return h;
}

}  // namespace granular::detail
