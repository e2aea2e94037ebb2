// granular::io — results files: estimators' named arrays <-> HDF5 groups.
// See granular/io/results.hpp for the layout; docs/format.md for the full
// description and the encodings.
#include "granular/io/results.hpp"

#include <hdf5.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <optional>

#include "granular/atomic_file.hpp"
#include "granular/io/file_kind.hpp"
#include "granular/version.hpp"
#include "h5.hpp"

namespace granular::io {
namespace {

using detail::Handle;
using estimators::Estimator;
using estimators::NamedArray;
using estimators::Options;

// 2.0: /run attributes, estimator options and extra groups' attributes
// stored with their type (numbers, lists of numbers, booleans; 1.x: all
// strings), each dataset's `dims` and `components`, the /h5md group. 1.1:
// integer attributes unsigned 64-bit (1.0: int64). Every 1.x file is read.
constexpr std::uint64_t kFormatMajor = 2, kFormatMinor = 0;
constexpr std::uint64_t kOldestMajor = 1;

[[noreturn]] void fail(const std::string& where, const std::string& what) {
  throw ResultsFileError(where + ": " + what);
}

// Runs f, turning the io layer's std::runtime_error into ResultsFileError.
template <typename F>
auto as_results_error(F&& f) {
  try {
    return f();
  } catch (const ResultsFileError&) {
    throw;
  } catch (const std::runtime_error& e) {
    throw ResultsFileError(e.what());
  }
}

// Strings are variable-length UTF-8 (the io layer's one string type).
void attr_string(hid_t loc, const std::string& name, const std::string& value, const std::string& where) {
  as_results_error([&] {
    detail::write_attr_string(loc, name.c_str(), value, where);
    return 0;
  });
}

// A value given as text, stored with its type (detail::write_attr_value).
void attr_value(hid_t loc, const std::string& name, const std::string& value, const std::string& where) {
  as_results_error([&] {
    detail::write_attr_value(loc, name.c_str(), value, where);
    return 0;
  });
}

std::string read_attr_string(hid_t loc, const std::string& name, const std::string& where) {
  return as_results_error([&] { return detail::read_attr_string(loc, name.c_str(), where); });
}

// Any typed value (or the string of a 1.x file) as text.
std::string read_attr_text(hid_t loc, const std::string& name, const std::string& where) {
  return as_results_error([&] { return detail::read_attr_text(loc, name.c_str(), where); });
}

// The HDF5 type an estimator's option is stored with: its declared type
// (a float written as "1" is still a double); the empty text of an empty list
// is a string.
detail::ValueType stored_type(estimators::OptionType declared, const std::string& text) {
  using detail::ValueType;
  using estimators::OptionType;
  switch (declared) {
    case OptionType::kBool:
      return ValueType::kBool;
    case OptionType::kInteger:
      return ValueType::kInt;
    case OptionType::kFloat:
      return ValueType::kFloat;
    case OptionType::kString:
      return ValueType::kString;
    case OptionType::kIntegerList:
      return text.empty() ? ValueType::kString : ValueType::kIntList;
    case OptionType::kFloatList:
      return text.empty() ? ValueType::kString : ValueType::kFloatList;
  }
  return detail::value_type(text);
}

// An option's text as JSON of its type (the `options` attribute): the same
// type as the per-key attribute, so the two agree on reading.
nlohmann::json json_value(const std::string& text, detail::ValueType type) {
  switch (type) {
    case detail::ValueType::kString:
      return text;
    case detail::ValueType::kBool:
      return text == "true";
    case detail::ValueType::kInt:
      return std::stoll(text);
    case detail::ValueType::kUInt:
      return std::stoull(text);
    case detail::ValueType::kFloat:
      return std::stod(text);
    case detail::ValueType::kIntList:
    case detail::ValueType::kFloatList: {
      const detail::ValueType item =
          type == detail::ValueType::kIntList ? detail::ValueType::kInt : detail::ValueType::kFloat;
      nlohmann::json a = nlohmann::json::array();
      std::size_t from = 0;
      while (from <= text.size()) {
        const std::size_t to = std::min(text.find(',', from), text.size());
        a.push_back(json_value(text.substr(from, to - from), item));
        from = to + 1;
      }
      return a;
    }
  }
  return text;
}

// The text of a JSON option value (strings of 1.x files as they are); empty
// optional for a type options never have (objects, null, nested lists).
std::optional<std::string> json_text(const nlohmann::json& v, bool nested = false) {
  if (v.is_string()) return nested ? std::nullopt : std::optional<std::string>(v.get<std::string>());
  if (v.is_boolean()) return v.get<bool>() ? "true" : "false";
  if (v.is_number_unsigned()) return std::to_string(v.get<std::uint64_t>());
  if (v.is_number_integer()) return std::to_string(v.get<std::int64_t>());
  if (v.is_number_float()) return detail::number_text(v.get<double>());
  if (v.is_array() && !nested) {
    std::string s;
    for (std::size_t k = 0; k < v.size(); ++k) {
      const std::optional<std::string> item = json_text(v[k], true);
      if (!item) return std::nullopt;
      s += (k ? "," : "") + *item;
    }
    return s;
  }
  return std::nullopt;
}

void write_array(hid_t group, const NamedArray& a, const std::string& where) {
  const int rank = static_cast<int>(a.shape.size());
  std::vector<hsize_t> dims(a.shape.begin(), a.shape.end());
  Handle sp(rank == 0 ? H5Screate(H5S_SCALAR) : H5Screate_simple(rank, dims.data(), nullptr), H5Sclose);
  Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
  const std::size_t n = a.size();
  if (rank > 0 && n >= 4096 && H5Zfilter_avail(H5Z_FILTER_DEFLATE) > 0) {
    // Chunks of about 1 MiB along the first axis.
    std::vector<hsize_t> chunk = dims;
    const std::size_t row = n / std::max<std::size_t>(a.shape[0], 1);
    chunk[0] = std::max<hsize_t>(1, std::min<hsize_t>(dims[0], (1u << 17) / std::max<std::size_t>(row, 1)));
    for (hsize_t& c : chunk) c = std::max<hsize_t>(c, 1);
    H5Pset_chunk(dcpl.get(), rank, chunk.data());
    H5Pset_shuffle(dcpl.get());
    H5Pset_deflate(dcpl.get(), 4);
  }
  const hid_t file_type = a.integer ? H5T_STD_I64LE : H5T_IEEE_F64LE;
  const hid_t mem_type = a.integer ? H5T_NATIVE_INT64 : H5T_NATIVE_DOUBLE;
  Handle d(H5Dcreate2(group, a.name.c_str(), file_type, sp.get(), H5P_DEFAULT, dcpl.get(), H5P_DEFAULT), H5Dclose);
  if (!d.ok()) fail(where, "cannot create dataset " + a.name);
  const void* data = a.integer ? static_cast<const void*>(a.i64.data()) : static_cast<const void*>(a.f64.data());
  if (n > 0 && H5Dwrite(d.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0) {
    fail(where, "cannot write dataset " + a.name);
  }
  attr_string(d.get(), "unit", a.unit, where + "/" + a.name);
  attr_string(d.get(), "description", a.description, where + "/" + a.name);
  if (!a.dims.empty()) {
    if (a.dims.size() != a.shape.size())
      fail(where + "/" + a.name,
           "dims name " + std::to_string(a.dims.size()) + " axes, the array has " + std::to_string(a.shape.size()));
    as_results_error([&] {
      detail::write_attr_strings(d.get(), "dims", a.dims, where + "/" + a.name);
      return 0;
    });
  }
  if (!a.components.empty()) {
    if (a.shape.empty() || a.components.size() != a.shape.back()) {
      fail(where + "/" + a.name, "components name " + std::to_string(a.components.size()) +
                                     " components, the last axis has " +
                                     std::to_string(a.shape.empty() ? 0 : a.shape.back()));
    }
    as_results_error([&] {
      detail::write_attr_strings(d.get(), "components", a.components, where + "/" + a.name);
      return 0;
    });
  }
}

void write_arrays(hid_t group, const std::vector<NamedArray>& arrays, const std::string& where) {
  for (const NamedArray& a : arrays) write_array(group, a, where);
}

// Reads one stored array. Only integer and floating-point datasets of at most
// 64 bits are accepted, sizes are checked against what the file can hold
// before allocating, and unsigned values above int64's range are refused;
// `stored_bits` keeps the stored width so that consumers can refuse a
// narrower type than they wrote (Estimator::load_state compares layouts).
NamedArray read_dataset(hid_t group, const std::string& name, const std::string& at) {
  Handle d(H5Dopen2(group, name.c_str(), H5P_DEFAULT), H5Dclose);
  if (!d.ok()) fail(at, "not a dataset");
  Handle t(H5Dget_type(d.get()), H5Tclose);
  const H5T_class_t cls = t.ok() ? H5Tget_class(t.get()) : H5T_NO_CLASS;
  if (cls != H5T_INTEGER && cls != H5T_FLOAT) fail(at, "is neither integer nor floating-point");
  const std::size_t bytes = H5Tget_size(t.get());
  if (bytes > 8) fail(at, "has " + std::to_string(8 * bytes) + "-bit values (at most 64 are read)");
  const std::vector<hsize_t> dims = as_results_error([&] { return detail::checked_extent(d.get(), 8, at); });
  NamedArray a;
  a.name = name;
  a.shape.assign(dims.begin(), dims.end());
  a.integer = cls == H5T_INTEGER;
  a.stored_bits = static_cast<int>(8 * bytes);
  const std::size_t n = a.size();
  if (a.integer) {
    const bool unsigned64 = H5Tget_sign(t.get()) == H5T_SGN_NONE && bytes == 8;
    if (unsigned64) {
      std::vector<std::uint64_t> u(n);
      if (n > 0 && H5Dread(d.get(), H5T_NATIVE_UINT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, u.data()) < 0) {
        fail(at, "cannot read dataset");
      }
      a.i64.resize(n);
      for (std::size_t k = 0; k < n; ++k) {
        if (u[k] > static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max())) {
          fail(at, "value " + std::to_string(u[k]) + " at index " + std::to_string(k) + " exceeds int64");
        }
        a.i64[k] = static_cast<std::int64_t>(u[k]);
      }
    } else {
      a.i64.resize(n);
      if (n > 0 && H5Dread(d.get(), H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, a.i64.data()) < 0) {
        fail(at, "cannot read dataset");
      }
    }
  } else {
    a.f64.resize(n);
    if (n > 0 && H5Dread(d.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, a.f64.data()) < 0) {
      fail(at, "cannot read dataset");
    }
  }
  if (detail::has_attr(d.get(), "unit")) a.unit = read_attr_string(d.get(), "unit", at);
  if (detail::has_attr(d.get(), "description")) a.description = read_attr_string(d.get(), "description", at);
  if (detail::has_attr(d.get(), "dims")) {
    a.dims = as_results_error([&] { return detail::read_attr_strings(d.get(), "dims", at); });
    if (a.dims.size() != a.shape.size())
      fail(at, "attribute dims names " + std::to_string(a.dims.size()) + " axes, the dataset has " +
                   std::to_string(a.shape.size()));
  }
  if (detail::has_attr(d.get(), "components")) {
    a.components = as_results_error([&] { return detail::read_attr_strings(d.get(), "components", at); });
    if (a.shape.empty() || a.components.size() != a.shape.back()) {
      fail(at, "attribute components names " + std::to_string(a.components.size()) +
                   " components, not the length of the last axis");
    }
  }
  return a;
}

std::vector<NamedArray> read_group(hid_t group, const std::string& where) {
  std::vector<NamedArray> out;
  for (const std::string& name : detail::link_names(group))
    out.push_back(read_dataset(group, name, where + "/" + name));
  return out;
}

void write_estimator(hid_t all, const Estimator& e, const std::string& path) {
  const std::string where = path + ": /estimators/" + e.name();
  const Handle g = detail::create_group(all, e.name().c_str(), where, true);
  std::string description;
  for (const estimators::RegistryEntry& r : estimators::registered_estimators()) {
    if (r.name == e.name()) description = r.description;
  }
  attr_string(g.get(), "name", e.name(), where);
  attr_string(g.get(), "description", description, where);
  nlohmann::json opts = nlohmann::json::object();
  for (const auto& option : e.options()) {
    const std::string& k = option.first;  // not a structured binding: clang 14 cannot capture one in a lambda
    const std::string& v = option.second;
    const auto declared = e.option_types().find(k);
    const detail::ValueType type =
        declared == e.option_types().end() ? detail::value_type(v) : stored_type(declared->second, v);
    opts[k] = json_value(v, type);
    as_results_error([&] {
      detail::write_attr_typed(g.get(), ("option." + k).c_str(), v, type, where);
      return 0;
    });
  }
  attr_string(g.get(), "options", opts.dump(), where);
  {
    const Handle s = detail::create_group(g.get(), "state", where, true);
    write_arrays(s.get(), e.state(), where + "/state");
  }
  {
    const Handle r = detail::create_group(g.get(), "results", where, true);
    write_arrays(r.get(), e.results(), where + "/results");
  }
}

// The stored options: the JSON object `options`, which must agree with the
// per-key attributes `option.KEY` (a file edited in one place and not the
// other is refused, naming the key). Both are typed (numbers, lists of
// numbers, booleans) or, in 1.x files, strings; each becomes its text.
Options read_options(hid_t g, const std::string& where) {
  Options opts;
  try {
    const nlohmann::json j = nlohmann::json::parse(read_attr_string(g, "options", where));
    if (!j.is_object()) fail(where, "attribute options is not a JSON object");
    for (const auto& [k, v] : j.items()) {
      const std::optional<std::string> text = json_text(v);
      if (!text)
        fail(where, "attribute options: key " + k + " is not a string, a number, a boolean or a list of numbers");
      opts[k] = *text;
    }
  } catch (const nlohmann::json::exception& e) {
    fail(where, std::string("bad options attribute: ") + e.what());
  }
  for (const std::string& a : detail::attr_names(g)) {
    if (a.rfind("option.", 0) != 0) continue;
    const std::string key = a.substr(7);
    const std::string v = read_attr_text(g, a, where);
    const auto it = opts.find(key);
    if (it == opts.end() || it->second != v) {
      fail(where, "attribute " + a + " = \"" + v + "\" disagrees with the options attribute (" +
                      (it == opts.end() ? std::string("absent there") : "\"" + it->second + "\"") + ")");
    }
  }
  return opts;
}

// The format tag and the major version, refused with the attribute named.
ResultsSummary check_format(hid_t file, const std::string& path) {
  const detail::Kind kind = detail::kind_of(file);
  if (kind == detail::Kind::kStream || kind == detail::Kind::kCheckpoint) {
    throw ResultsFileError(wrong_kind_message(
        path, kind == detail::Kind::kStream ? FileKind::kStream : FileKind::kCheckpoint, FileKind::kResults));
  }
  if (kind != detail::Kind::kResults) {
    fail(path, "not a granular results file (attribute format != \"granular-results\")");
  }
  ResultsSummary out;
  out.format_major = as_results_error([&] { return detail::read_attr_u64(file, "format_version_major", path); });
  if (out.format_major < kOldestMajor || out.format_major > kFormatMajor) {
    fail(path, "format_version_major: results format version " + std::to_string(out.format_major) +
                   " is not supported (this build reads " + std::to_string(kOldestMajor) + " to " +
                   std::to_string(kFormatMajor) + ")");
  }
  if (detail::has_attr(file, "format_version_minor")) {
    out.format_minor = as_results_error([&] { return detail::read_attr_u64(file, "format_version_minor", path); });
  }
  return out;
}

ResultsFile read_open_results(hid_t file, const std::string& path) {
  ResultsFile out;
  out.path = path;
  check_format(file, path);
  out.creator = read_attr_string(file, "creator", path);
  {
    const Handle g = as_results_error([&] { return detail::open_group(file, "scene", path); });
    out.scene = as_results_error([&] { return detail::read_scene_attrs(g.get(), path + ": /scene"); });
  }
  if (H5Lexists(file, "run", H5P_DEFAULT) > 0) {
    const Handle g = as_results_error([&] { return detail::open_group(file, "run", path); });
    for (const std::string& n : detail::attr_names(g.get())) out.run[n] = read_attr_text(g.get(), n, path + ": /run");
  }
  const Handle all = as_results_error([&] { return detail::open_group(file, "estimators", path); });
  for (const std::string& name : detail::link_names(all.get())) {
    const std::string where = path + ": /estimators/" + name;
    const Handle g = as_results_error([&] { return detail::open_group(all.get(), name.c_str(), where); });
    const Options opts = read_options(g.get(), where);
    std::unique_ptr<Estimator> est;
    try {
      est = estimators::make_estimator(name, out.scene, opts);
    } catch (const std::exception& e) {
      fail(where, e.what());
    }
    const Handle s = as_results_error([&] { return detail::open_group(g.get(), "state", where); });
    std::vector<NamedArray> state = read_group(s.get(), where + "/state");
    try {
      est->load_state(state);
    } catch (const ResultsFileError&) {
      throw;
    } catch (const std::exception& e) {
      fail(where + "/state", e.what());
    }
    out.estimators.push_back(std::move(est));
  }
  return out;
}

Handle open_file(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) fail(path, "no such file");
  Handle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!file.ok()) fail(path, "not an HDF5 file (or truncated)");
  return file;
}

std::vector<NamedArray> read_open_arrays(hid_t file, const std::string& path, const std::string& group) {
  const Handle g = as_results_error([&] { return detail::open_group(file, group.c_str(), path); });
  return read_group(g.get(), path + ": " + group);
}

}  // namespace

void write_results(const std::string& path, const std::vector<const Estimator*>& estimators,
                   const std::map<std::string, std::string>& run, const std::vector<ExtraGroup>& extra) {
  if (estimators.empty()) throw ResultsFileError(path + ": no estimators to write");
  const Scene& scene = estimators.front()->scene();
  for (const Estimator* e : estimators) {
    if (estimators::scene_key(e->scene()) != estimators::scene_key(scene))
      fail(path, e->name() + " was built for another scene");
    for (const Estimator* f : estimators) {
      if (f != e && f->name() == e->name()) fail(path, "two estimators named " + e->name());
    }
  }
  // The file is built in memory (HDF5's core driver, no backing store), so
  // HDF5 never writes to disk itself and cannot fail half-way through a flush
  // or close; replace_file then writes the image, checking every step, and
  // replaces PATH only on success (granular/atomic_file.hpp).
  std::vector<char> image;
  as_results_error([&] {
    const detail::Silence quiet;
    Handle file = detail::create_memory_file(path, true);
    attr_string(file.get(), "format", "granular-results", path);
    detail::write_attr_u64(file.get(), "format_version_major", kFormatMajor, path);
    detail::write_attr_u64(file.get(), "format_version_minor", kFormatMinor, path);
    attr_string(file.get(), "creator", std::string("granular ") + kVersion, path);
    detail::write_h5md(file.get(), "", path + ": /h5md");
    {
      const Handle g = detail::create_group(file.get(), "scene", path);
      detail::write_scene_attrs(g.get(), scene, path + ": /scene");
    }
    {
      const Handle g = detail::create_group(file.get(), "run", path);
      for (const auto& [k, v] : run) attr_value(g.get(), k, v, path + ": /run");
    }
    const Handle all = detail::create_group(file.get(), "estimators", path, true);
    for (const Estimator* e : estimators) write_estimator(all.get(), *e, path);
    for (const ExtraGroup& x : extra) {
      // "/a/b": every level opened or created in order.
      const std::string where = path + ": " + x.path;
      std::vector<Handle> levels;
      std::size_t from = 1;
      while (from <= x.path.size()) {
        const std::size_t to = std::min(x.path.find('/', from), x.path.size());
        const std::string name = x.path.substr(from, to - from);
        const hid_t parent = levels.empty() ? file.get() : levels.back().get();
        if (name.empty()) fail(where, "not a group path");
        levels.push_back(H5Lexists(parent, name.c_str(), H5P_DEFAULT) > 0
                             ? detail::open_group(parent, name.c_str(), where)
                             : detail::create_group(parent, name.c_str(), where, true));
        from = to + 1;
      }
      if (levels.empty()) fail(where, "not a group path");
      for (const auto& [k, v] : x.attributes) attr_value(levels.back().get(), k, v, where);
      write_arrays(levels.back().get(), x.arrays, where);
    }
    image = detail::take_image(file, path);
    return 0;
  });
  try {
    replace_file(path, std::string_view(image.data(), image.size()));
  } catch (const FileWriteError& e) {
    throw ResultsFileError(e.what());
  }
}

ResultsFile read_results(const std::string& path) {
  const detail::Silence quiet;
  const Handle file = open_file(path);
  return read_open_results(file.get(), path);
}

ResultsFile read_results_image(std::string_view bytes, const std::string& name) {
  const detail::Silence quiet;
  const Handle file = as_results_error([&] { return detail::open_image(bytes, name); });
  return read_open_results(file.get(), name);
}

ResultsSummary probe_results(const std::string& path) {
  const detail::Silence quiet;
  const Handle file = open_file(path);
  ResultsSummary out = check_format(file.get(), path);
  if (H5Lexists(file.get(), "estimators", H5P_DEFAULT) > 0) {
    const Handle all = as_results_error([&] { return detail::open_group(file.get(), "estimators", path); });
    out.estimators = detail::link_names(all.get());
  }
  return out;
}

bool has_group(const std::string& path, const std::string& group) {
  const detail::Silence quiet;
  const Handle file = open_file(path);
  std::string prefix;
  for (std::size_t k = 0; k <= group.size(); ++k) {  // every level must exist (H5Lexists needs its parents)
    if (k == group.size() || (group[k] == '/' && k > 0)) {
      prefix = group.substr(0, k);
      if (H5Lexists(file.get(), prefix.c_str(), H5P_DEFAULT) <= 0) return false;
    }
  }
  return true;
}

std::vector<NamedArray> read_arrays(const std::string& path, const std::string& group) {
  const detail::Silence quiet;
  const Handle file = open_file(path);
  return read_open_arrays(file.get(), path, group);
}

}  // namespace granular::io
