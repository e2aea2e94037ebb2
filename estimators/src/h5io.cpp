// Results files: named arrays <-> HDF5 groups (C API). See h5io.hpp for the
// layout; docs/format.md for the full description.
#include "granular/estimators/h5io.hpp"

#include <hdf5.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdio>
#include <deque>
#include <cstring>
#include <filesystem>
#include <functional>

#include "granular/atomic_file.hpp"
#include "granular/version.hpp"

namespace granular::estimators {
namespace {

constexpr int kFormatMajor = 1, kFormatMinor = 0;

[[noreturn]] void fail(const std::string& where, const std::string& what) {
  throw ResultsFileError(where + ": " + what);
}

struct H {
  hid_t id = -1;
  herr_t (*close)(hid_t) = nullptr;
  H(hid_t i, herr_t (*c)(hid_t)) : id(i), close(c) {}
  H(const H&) = delete;
  H& operator=(const H&) = delete;
  ~H() {
    if (id >= 0 && close) close(id);
  }
  bool ok() const { return id >= 0; }
};

// Silences HDF5's own error printing while in scope (we report our own).
struct Quiet {
  H5E_auto2_t func = nullptr;
  void* data = nullptr;
  Quiet() {
    H5Eget_auto2(H5E_DEFAULT, &func, &data);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  ~Quiet() { H5Eset_auto2(H5E_DEFAULT, func, data); }
};

hid_t string_type() {
  const hid_t t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, H5T_VARIABLE);
  H5Tset_cset(t, H5T_CSET_UTF8);
  return t;
}

void attr_string(hid_t loc, const std::string& name, const std::string& value, const std::string& where) {
  H t(string_type(), H5Tclose);
  H sp(H5Screate(H5S_SCALAR), H5Sclose);
  if (H5Aexists(loc, name.c_str()) > 0) H5Adelete(loc, name.c_str());
  H a(H5Acreate2(loc, name.c_str(), t.id, sp.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  const char* p = value.c_str();
  if (!a.ok() || H5Awrite(a.id, t.id, &p) < 0) fail(where, "cannot write attribute " + name);
}

void attr_double(hid_t loc, const std::string& name, double v, const std::string& where) {
  H sp(H5Screate(H5S_SCALAR), H5Sclose);
  H a(H5Acreate2(loc, name.c_str(), H5T_IEEE_F64LE, sp.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!a.ok() || H5Awrite(a.id, H5T_NATIVE_DOUBLE, &v) < 0) fail(where, "cannot write attribute " + name);
}

void attr_int(hid_t loc, const std::string& name, std::int64_t v, const std::string& where) {
  H sp(H5Screate(H5S_SCALAR), H5Sclose);
  H a(H5Acreate2(loc, name.c_str(), H5T_STD_I64LE, sp.id, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!a.ok() || H5Awrite(a.id, H5T_NATIVE_INT64, &v) < 0) fail(where, "cannot write attribute " + name);
}

bool has_attr(hid_t loc, const std::string& name) { return H5Aexists(loc, name.c_str()) > 0; }

std::string read_attr_string(hid_t loc, const std::string& name, const std::string& where) {
  if (!has_attr(loc, name)) fail(where, "missing attribute " + name);
  H a(H5Aopen(loc, name.c_str(), H5P_DEFAULT), H5Aclose);
  H ft(H5Aget_type(a.id), H5Tclose);
  if (H5Tget_class(ft.id) != H5T_STRING) fail(where, "attribute " + name + " is not a string");
  if (H5Tis_variable_str(ft.id) > 0) {
    H mt(string_type(), H5Tclose);
    char* p = nullptr;
    if (H5Aread(a.id, mt.id, &p) < 0) fail(where, "cannot read attribute " + name);
    std::string s = p ? p : "";
    H5free_memory(p);
    return s;
  }
  const std::size_t n = H5Tget_size(ft.id);
  std::string s(n, '\0');
  H mt(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(mt.id, n);
  if (H5Aread(a.id, mt.id, s.data()) < 0) fail(where, "cannot read attribute " + name);
  s.resize(std::strlen(s.c_str()));
  return s;
}

double read_attr_double(hid_t loc, const std::string& name, const std::string& where) {
  if (!has_attr(loc, name)) fail(where, "missing attribute " + name);
  H a(H5Aopen(loc, name.c_str(), H5P_DEFAULT), H5Aclose);
  double v = 0;
  if (H5Aread(a.id, H5T_NATIVE_DOUBLE, &v) < 0) fail(where, "cannot read attribute " + name);
  return v;
}

std::int64_t read_attr_int(hid_t loc, const std::string& name, const std::string& where) {
  if (!has_attr(loc, name)) fail(where, "missing attribute " + name);
  H a(H5Aopen(loc, name.c_str(), H5P_DEFAULT), H5Aclose);
  std::int64_t v = 0;
  if (H5Aread(a.id, H5T_NATIVE_INT64, &v) < 0) fail(where, "cannot read attribute " + name);
  return v;
}

hid_t make_group(hid_t loc, const std::string& name, const std::string& where) {
  const hid_t g = H5Gcreate2(loc, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  if (g < 0) fail(where, "cannot create group " + name);
  return g;
}

void write_array(hid_t group, const NamedArray& a, const std::string& where) {
  const int rank = static_cast<int>(a.shape.size());
  std::vector<hsize_t> dims(a.shape.begin(), a.shape.end());
  H sp(rank == 0 ? H5Screate(H5S_SCALAR) : H5Screate_simple(rank, dims.data(), nullptr), H5Sclose);
  H dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose);
  const std::size_t n = a.size();
  if (rank > 0 && n >= 4096 && H5Zfilter_avail(H5Z_FILTER_DEFLATE) > 0) {
    // Chunks of about 1 MiB along the first axis.
    std::vector<hsize_t> chunk = dims;
    const std::size_t row = n / std::max<std::size_t>(a.shape[0], 1);
    chunk[0] = std::max<hsize_t>(1, std::min<hsize_t>(dims[0], (1u << 17) / std::max<std::size_t>(row, 1)));
    for (hsize_t& c : chunk) c = std::max<hsize_t>(c, 1);
    H5Pset_chunk(dcpl.id, rank, chunk.data());
    H5Pset_shuffle(dcpl.id);
    H5Pset_deflate(dcpl.id, 4);
  }
  const hid_t file_type = a.integer ? H5T_STD_I64LE : H5T_IEEE_F64LE;
  const hid_t mem_type = a.integer ? H5T_NATIVE_INT64 : H5T_NATIVE_DOUBLE;
  H d(H5Dcreate2(group, a.name.c_str(), file_type, sp.id, H5P_DEFAULT, dcpl.id, H5P_DEFAULT), H5Dclose);
  if (!d.ok()) fail(where, "cannot create dataset " + a.name);
  const void* data = a.integer ? static_cast<const void*>(a.i64.data()) : static_cast<const void*>(a.f64.data());
  if (n > 0 && H5Dwrite(d.id, mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0) {
    fail(where, "cannot write dataset " + a.name);
  }
  attr_string(d.id, "unit", a.unit, where + "/" + a.name);
  attr_string(d.id, "description", a.description, where + "/" + a.name);
}

void write_arrays(hid_t group, const std::vector<NamedArray>& arrays, const std::string& where) {
  for (const NamedArray& a : arrays) write_array(group, a, where);
}

std::vector<NamedArray> read_group(hid_t group, const std::string& where) {
  std::vector<std::string> names;
  H5Literate(
      group, H5_INDEX_CRT_ORDER, H5_ITER_INC, nullptr,
      [](hid_t, const char* name, const H5L_info_t*, void* op) -> herr_t {
        static_cast<std::vector<std::string>*>(op)->push_back(name);
        return 0;
      },
      &names);
  if (names.empty()) {
    H5Literate(
        group, H5_INDEX_NAME, H5_ITER_INC, nullptr,
        [](hid_t, const char* name, const H5L_info_t*, void* op) -> herr_t {
          static_cast<std::vector<std::string>*>(op)->push_back(name);
          return 0;
        },
        &names);
  }
  std::vector<NamedArray> out;
  for (const std::string& name : names) {
    const std::string at = where + "/" + name;
    H d(H5Dopen2(group, name.c_str(), H5P_DEFAULT), H5Dclose);
    if (!d.ok()) fail(at, "cannot open dataset");
    H sp(H5Dget_space(d.id), H5Sclose);
    const int rank = H5Sget_simple_extent_ndims(sp.id);
    if (rank < 0) fail(at, "cannot read the dataset's shape");
    std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
    if (rank > 0) H5Sget_simple_extent_dims(sp.id, dims.data(), nullptr);
    H t(H5Dget_type(d.id), H5Tclose);
    NamedArray a;
    a.name = name;
    a.shape.assign(dims.begin(), dims.end());
    a.integer = H5Tget_class(t.id) == H5T_INTEGER;
    const std::size_t n = a.size();
    if (a.integer) {
      a.i64.resize(n);
      if (n > 0 && H5Dread(d.id, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, a.i64.data()) < 0) {
        fail(at, "cannot read dataset");
      }
    } else {
      a.f64.resize(n);
      if (n > 0 && H5Dread(d.id, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, a.f64.data()) < 0) {
        fail(at, "cannot read dataset");
      }
    }
    if (has_attr(d.id, "unit")) a.unit = read_attr_string(d.id, "unit", at);
    if (has_attr(d.id, "description")) a.description = read_attr_string(d.id, "description", at);
    out.push_back(std::move(a));
  }
  return out;
}

// --- the scene as attributes ---------------------------------------------------------

#define GRANULAR_RESULTS_SCENE_DOUBLES(X) \
  X(width) X(height) X(eps_d) X(delta_cut) X(mass) X(mu) X(mu_wall) X(tc) X(v_threshold) X(collapse_dt) X(p) \
  X(inject_height) X(init_temperature) X(init_spacing) X(init_fill_height)
#define GRANULAR_RESULTS_SCENE_INTS(X) X(grains) X(collapse_count) X(inject_tries) X(seed) X(sync_every) X(sieve)

void write_scene(hid_t g, const Scene& s, const std::string& where) {
#define W_D(f) attr_double(g, #f, static_cast<double>(s.f), where);
#define W_I(f) attr_int(g, #f, static_cast<std::int64_t>(s.f), where);
  GRANULAR_RESULTS_SCENE_DOUBLES(W_D)
  GRANULAR_RESULTS_SCENE_INTS(W_I)
#undef W_D
#undef W_I
  attr_int(g, "domain", static_cast<std::int64_t>(s.domain), where);
  attr_int(g, "init", static_cast<std::int64_t>(s.init), where);
  attr_int(g, "collapse_model", static_cast<std::int64_t>(s.collapse_model), where);
  attr_double(g, "gravity_x", s.gravity.x, where);
  attr_double(g, "gravity_y", s.gravity.y, where);
  attr_double(g, "inject_velocity_x", s.inject_velocity.x, where);
  attr_double(g, "inject_velocity_y", s.inject_velocity.y, where);
  attr_string(g, "source", s.source, where);
  attr_string(g, "name", s.name, where);
  attr_string(g, "text", s.text, where);
  attr_string(g, "init_file", s.init_file, where);
  attr_double(g, "init_packing_fraction", s.init_packing_fraction, where);
  attr_double(g, "init_growth_rate", s.init_growth_rate, where);
  attr_int(g, "init_max_events", static_cast<std::int64_t>(s.init_max_events), where);
  attr_int(g, "init_start", static_cast<std::int64_t>(s.init_start), where);
  attr_string(g, "domain_name", s.domain == DomainKind::kChute ? "chute"
                                 : s.domain == DomainKind::kPeriodic ? "periodic" : "box", where);
}

Scene read_scene(hid_t g, const std::string& where) {
  Scene s;
#define R_D(f) s.f = static_cast<decltype(s.f)>(read_attr_double(g, #f, where));
#define R_I(f) s.f = static_cast<decltype(s.f)>(read_attr_int(g, #f, where));
  GRANULAR_RESULTS_SCENE_DOUBLES(R_D)
  GRANULAR_RESULTS_SCENE_INTS(R_I)
#undef R_D
#undef R_I
  s.domain = static_cast<DomainKind>(read_attr_int(g, "domain", where));
  s.init = static_cast<InitKind>(read_attr_int(g, "init", where));
  s.collapse_model = static_cast<CollapseModel>(read_attr_int(g, "collapse_model", where));
  s.gravity = {read_attr_double(g, "gravity_x", where), read_attr_double(g, "gravity_y", where)};
  s.inject_velocity = {read_attr_double(g, "inject_velocity_x", where), read_attr_double(g, "inject_velocity_y", where)};
  s.source = read_attr_string(g, "source", where);
  s.name = read_attr_string(g, "name", where);
  s.text = read_attr_string(g, "text", where);
  s.init_file = read_attr_string(g, "init_file", where);
  // init.kind = "compress" keys: absent from files written before that kind existed.
  if (has_attr(g, "init_packing_fraction")) s.init_packing_fraction = read_attr_double(g, "init_packing_fraction", where);
  if (has_attr(g, "init_growth_rate")) s.init_growth_rate = read_attr_double(g, "init_growth_rate", where);
  if (has_attr(g, "init_max_events")) s.init_max_events = static_cast<std::uint64_t>(read_attr_int(g, "init_max_events", where));
  if (has_attr(g, "init_start")) s.init_start = static_cast<InitStart>(read_attr_int(g, "init_start", where));
  try {
    validate(s);
  } catch (const std::exception& e) {
    fail(where, std::string("stored scene is invalid: ") + e.what());
  }
  return s;
}

}  // namespace

void write_results(const std::string& path, const std::vector<const Estimator*>& estimators,
                   const std::map<std::string, std::string>& run, const std::vector<ExtraGroup>& extra) {
  if (estimators.empty()) throw ResultsFileError(path + ": no estimators to write");
  const Scene& scene = estimators.front()->scene();
  for (const Estimator* e : estimators) {
    if (scene_key(e->scene()) != scene_key(scene)) fail(path, e->name() + " was built for another scene");
    for (const Estimator* f : estimators) {
      if (f != e && f->name() == e->name()) fail(path, "two estimators named " + e->name());
    }
  }
  // The file is built in memory (HDF5's core driver, no backing store), so
  // HDF5 never writes to disk itself and cannot fail half-way through a flush
  // or close; replace_file then writes the image, checking every step, and
  // replaces PATH only on success (granular/atomic_file.hpp).
  std::vector<char> image;
  {
    Quiet quiet;
    H fcpl(H5Pcreate(H5P_FILE_CREATE), H5Pclose);
    H5Pset_link_creation_order(fcpl.id, H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
    H fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
    if (!fapl.ok() || H5Pset_fapl_core(fapl.id, 1 << 20, 0) < 0) fail(path, "cannot set up the file in memory");
    H file(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.id, fapl.id), H5Fclose);
    if (!file.ok()) fail(path, "cannot create the file (in memory)");
    attr_string(file.id, "format", "granular-results", path);
    attr_int(file.id, "format_version_major", kFormatMajor, path);
    attr_int(file.id, "format_version_minor", kFormatMinor, path);
    attr_string(file.id, "creator", std::string("granular ") + kVersion, path);
    {
      H g(make_group(file.id, "scene", path), H5Gclose);
      write_scene(g.id, scene, path + ": /scene");
    }
    {
      H g(make_group(file.id, "run", path), H5Gclose);
      for (const auto& [k, v] : run) attr_string(g.id, k, v, path + ": /run");
    }
    H gcpl(H5Pcreate(H5P_GROUP_CREATE), H5Pclose);
    H5Pset_link_creation_order(gcpl.id, H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
    H all(H5Gcreate2(file.id, "estimators", H5P_DEFAULT, gcpl.id, H5P_DEFAULT), H5Gclose);
    if (!all.ok()) fail(path, "cannot create /estimators");
    for (const Estimator* e : estimators) {
      const std::string where = path + ": /estimators/" + e->name();
      H g(H5Gcreate2(all.id, e->name().c_str(), H5P_DEFAULT, gcpl.id, H5P_DEFAULT), H5Gclose);
      if (!g.ok()) fail(where, "cannot create the group");
      std::string description;
      for (const RegistryEntry& r : registered_estimators()) {
        if (r.name == e->name()) description = r.description;
      }
      attr_string(g.id, "name", e->name(), where);
      attr_string(g.id, "description", description, where);
      nlohmann::json opts = nlohmann::json::object();
      for (const auto& [k, v] : e->options()) {
        opts[k] = v;
        attr_string(g.id, "option." + k, v, where);
      }
      attr_string(g.id, "options", opts.dump(), where);
      {
        H s(H5Gcreate2(g.id, "state", H5P_DEFAULT, gcpl.id, H5P_DEFAULT), H5Gclose);
        write_arrays(s.id, e->state(), where + "/state");
      }
      {
        H r(H5Gcreate2(g.id, "results", H5P_DEFAULT, gcpl.id, H5P_DEFAULT), H5Gclose);
        write_arrays(r.id, e->results(), where + "/results");
      }
    }
    for (const ExtraGroup& x : extra) {
      // "/a/b": every level created in order (intermediate groups may exist).
      const std::string where = path + ": " + x.path;
      std::string at;
      hid_t last = -1;
      std::deque<H> levels;  // (H does not move)
      std::size_t from = 1;
      while (from <= x.path.size()) {
        const std::size_t to = std::min(x.path.find('/', from), x.path.size());
        at += "/" + x.path.substr(from, to - from);
        if (H5Lexists(file.id, at.c_str(), H5P_DEFAULT) > 0) {
          levels.emplace_back(H5Gopen2(file.id, at.c_str(), H5P_DEFAULT), H5Gclose);
        } else {
          levels.emplace_back(H5Gcreate2(file.id, at.c_str(), H5P_DEFAULT, gcpl.id, H5P_DEFAULT), H5Gclose);
        }
        if (!levels.back().ok()) fail(where, "cannot create the group");
        last = levels.back().id;
        from = to + 1;
      }
      if (last < 0) fail(where, "not a group path");
      for (const auto& [k, v] : x.attributes) attr_string(last, k, v, where);
      write_arrays(last, x.arrays, where);
    }
    if (H5Fflush(file.id, H5F_SCOPE_GLOBAL) < 0) fail(path, "cannot flush the file (in memory)");
    const ssize_t size = H5Fget_file_image(file.id, nullptr, 0);
    if (size <= 0) fail(path, "cannot take the file image");
    image.resize(static_cast<std::size_t>(size));
    if (H5Fget_file_image(file.id, image.data(), image.size()) != size) fail(path, "cannot take the file image");
    const hid_t id = file.id;
    file.id = -1;
    if (H5Fclose(id) < 0) fail(path, "cannot close the file (in memory)");
  }
  try {
    replace_file(path, std::string_view(image.data(), image.size()));
  } catch (const FileWriteError& e) {
    throw ResultsFileError(e.what());
  }
}

ResultsFile read_results(const std::string& path) {
  Quiet quiet;
  ResultsFile out;
  out.path = path;
  if (!std::filesystem::exists(path)) fail(path, "no such file");
  H file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!file.ok()) fail(path, "not an HDF5 file");
  if (!has_attr(file.id, "format") || read_attr_string(file.id, "format", path) != "granular-results") {
    fail(path, "not a granular results file (attribute format != \"granular-results\")");
  }
  const std::int64_t major = read_attr_int(file.id, "format_version_major", path);
  if (major != kFormatMajor) {
    fail(path, "results format version " + std::to_string(major) + " is not supported (this build reads " +
                   std::to_string(kFormatMajor) + ")");
  }
  out.creator = read_attr_string(file.id, "creator", path);
  {
    H g(H5Gopen2(file.id, "scene", H5P_DEFAULT), H5Gclose);
    if (!g.ok()) fail(path, "/scene: group missing");
    out.scene = read_scene(g.id, path + ": /scene");
  }
  if (H5Lexists(file.id, "run", H5P_DEFAULT) > 0) {
    H g(H5Gopen2(file.id, "run", H5P_DEFAULT), H5Gclose);
    std::vector<std::string> names;
    H5Aiterate2(
        g.id, H5_INDEX_NAME, H5_ITER_INC, nullptr,
        [](hid_t, const char* name, const H5A_info_t*, void* op) -> herr_t {
          static_cast<std::vector<std::string>*>(op)->push_back(name);
          return 0;
        },
        &names);
    for (const std::string& n : names) out.run[n] = read_attr_string(g.id, n, path + ": /run");
  }
  H all(H5Gopen2(file.id, "estimators", H5P_DEFAULT), H5Gclose);
  if (!all.ok()) fail(path, "/estimators: group missing");
  std::vector<std::string> names;
  H5Literate(
      all.id, H5_INDEX_NAME, H5_ITER_INC, nullptr,
      [](hid_t, const char* name, const H5L_info_t*, void* op) -> herr_t {
        static_cast<std::vector<std::string>*>(op)->push_back(name);
        return 0;
      },
      &names);
  for (const std::string& name : names) {
    const std::string where = path + ": /estimators/" + name;
    H g(H5Gopen2(all.id, name.c_str(), H5P_DEFAULT), H5Gclose);
    Options opts;
    try {
      const nlohmann::json j = nlohmann::json::parse(read_attr_string(g.id, "options", where));
      for (const auto& [k, v] : j.items()) opts[k] = v.get<std::string>();
    } catch (const nlohmann::json::exception& e) {
      fail(where, std::string("bad options attribute: ") + e.what());
    }
    std::unique_ptr<Estimator> est;
    try {
      est = make_estimator(name, out.scene, opts);
    } catch (const std::exception& e) {
      fail(where, e.what());
    }
    H s(H5Gopen2(g.id, "state", H5P_DEFAULT), H5Gclose);
    if (!s.ok()) fail(where, "state: group missing");
    try {
      est->load_state(read_group(s.id, where + "/state"));
    } catch (const ResultsFileError&) {
      throw;
    } catch (const std::exception& e) {
      fail(where, e.what());
    }
    out.estimators.push_back(std::move(est));
  }
  return out;
}

std::vector<NamedArray> read_arrays(const std::string& path, const std::string& group) {
  Quiet quiet;
  H file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
  if (!file.ok()) fail(path, "cannot open");
  H g(H5Gopen2(file.id, group.c_str(), H5P_DEFAULT), H5Gclose);
  if (!g.ok()) fail(path, group + ": group missing");
  return read_group(g.id, path + ": " + group);
}

}  // namespace granular::estimators
