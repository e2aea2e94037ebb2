// granular::io — the small HDF5 layer (h5.hpp).
#include "h5.hpp"

#include <cstring>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <type_traits>

namespace granular::detail {

void fail(const std::string& where, const std::string& what) { throw std::runtime_error(where + ": " + what); }

Silence::Silence() {
  H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
}
Silence::~Silence() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }

namespace {

template <typename T>
hid_t native_type() {
  if constexpr (std::is_same_v<T, double>) return H5T_NATIVE_DOUBLE;
  if constexpr (std::is_same_v<T, float>) return H5T_NATIVE_FLOAT;
  if constexpr (std::is_same_v<T, std::uint64_t>) return H5T_NATIVE_UINT64;
  if constexpr (std::is_same_v<T, std::int64_t>) return H5T_NATIVE_INT64;
  if constexpr (std::is_same_v<T, std::uint32_t>) return H5T_NATIVE_UINT32;
  if constexpr (std::is_same_v<T, std::uint8_t>) return H5T_NATIVE_UINT8;
}

void write_attr(hid_t loc, const char* name, hid_t file_type, hid_t mem_type, const void* v, const std::string& where) {
  if (H5Aexists(loc, name) > 0) H5Adelete(loc, name);
  Handle sp(H5Screate(H5S_SCALAR), H5Sclose);
  Handle a(H5Acreate2(loc, name, file_type, sp.get(), H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (!sp.ok() || !a.ok() || H5Awrite(a.get(), mem_type, v) < 0) {
    fail(where, std::string("cannot write attribute ") + name);
  }
}

// The attribute, opened, after checking it exists, is a scalar, and has the class wanted.
Handle open_attr(hid_t loc, const char* name, H5T_class_t want, const char* what, const std::string& where) {
  if (!has_attr(loc, name)) fail(where, std::string("missing attribute ") + name);
  Handle a(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
  if (!a.ok()) fail(where, std::string("cannot read attribute ") + name);
  Handle t(H5Aget_type(a.get()), H5Tclose);
  Handle sp(H5Aget_space(a.get()), H5Sclose);
  if (!t.ok() || !sp.ok()) fail(where, std::string("cannot read attribute ") + name);
  if (H5Tget_class(t.get()) != want) fail(where, std::string("attribute ") + name + " is not " + what);
  if (H5Sget_simple_extent_npoints(sp.get()) != 1) fail(where, std::string("attribute ") + name + " is not a scalar");
  return a;
}

}  // namespace

bool has_attr(hid_t loc, const char* name) { return H5Aexists(loc, name) > 0; }

void write_attr_double(hid_t loc, const char* name, double v, const std::string& where) {
  write_attr(loc, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &v, where);
}

void write_attr_u64(hid_t loc, const char* name, std::uint64_t v, const std::string& where) {
  write_attr(loc, name, H5T_STD_U64LE, H5T_NATIVE_UINT64, &v, where);
}

void write_attr_string(hid_t loc, const char* name, const std::string& v, const std::string& where) {
  Handle t(H5Tcopy(H5T_C_S1), H5Tclose);
  if (!t.ok() || H5Tset_size(t.get(), v.size() + 1) < 0) fail(where, std::string("cannot write attribute ") + name);
  write_attr(loc, name, t.get(), t.get(), v.c_str(), where);
}

double read_attr_double(hid_t loc, const char* name, const std::string& where) {
  Handle a = open_attr(loc, name, H5T_FLOAT, "a floating-point number", where);
  double v = 0;
  if (H5Aread(a.get(), H5T_NATIVE_DOUBLE, &v) < 0) fail(where, std::string("cannot read attribute ") + name);
  return v;
}

std::uint64_t read_attr_u64(hid_t loc, const char* name, const std::string& where) {
  Handle a = open_attr(loc, name, H5T_INTEGER, "an integer", where);
  Handle t(H5Aget_type(a.get()), H5Tclose);
  if (H5Tget_sign(t.get()) == H5T_SGN_2) {  // the older signed encoding
    std::int64_t v = 0;
    if (H5Aread(a.get(), H5T_NATIVE_INT64, &v) < 0) fail(where, std::string("cannot read attribute ") + name);
    if (v < 0) fail(where, std::string("attribute ") + name + " = " + std::to_string(v) + " is negative");
    return static_cast<std::uint64_t>(v);
  }
  std::uint64_t v = 0;
  if (H5Aread(a.get(), H5T_NATIVE_UINT64, &v) < 0) fail(where, std::string("cannot read attribute ") + name);
  return v;
}

std::string read_attr_string(hid_t loc, const char* name, const std::string& where) {
  Handle a = open_attr(loc, name, H5T_STRING, "a string", where);
  Handle t(H5Aget_type(a.get()), H5Tclose);
  std::string s;
  if (H5Tis_variable_str(t.get()) > 0) {
    Handle mt(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mt.get(), H5T_VARIABLE);
    H5Tset_cset(mt.get(), H5Tget_cset(t.get()));
    char* p = nullptr;
    if (H5Aread(a.get(), mt.get(), &p) < 0) fail(where, std::string("cannot read attribute ") + name);
    if (p != nullptr) s = p;
    H5free_memory(p);
    return s;
  }
  const std::size_t n = H5Tget_size(t.get());
  if (n == 0 || n > (std::size_t{1} << 30)) fail(where, std::string("attribute ") + name + " has an impossible length");
  s.assign(n, '\0');
  Handle mt(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(mt.get(), n);
  if (H5Aread(a.get(), mt.get(), s.data()) < 0) fail(where, std::string("cannot read attribute ") + name);
  s.resize(std::strlen(s.c_str()));
  return s;
}

std::vector<std::string> attr_names(hid_t loc) {
  std::vector<std::string> names;
  H5Aiterate2(
      loc, H5_INDEX_NAME, H5_ITER_INC, nullptr,
      [](hid_t, const char* name, const H5A_info_t*, void* op) -> herr_t {
        static_cast<std::vector<std::string>*>(op)->push_back(name);
        return 0;
      },
      &names);
  return names;
}

// --- groups and datasets ---------------------------------------------------------

Handle create_group(hid_t loc, const char* name, const std::string& where, bool track_order) {
  Handle gcpl(H5Pcreate(H5P_GROUP_CREATE), H5Pclose);
  if (track_order) H5Pset_link_creation_order(gcpl.get(), H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
  Handle g(H5Gcreate2(loc, name, H5P_DEFAULT, gcpl.get(), H5P_DEFAULT), H5Gclose);
  if (!g.ok()) fail(where, std::string("cannot create group ") + name);
  return g;
}

Handle open_group(hid_t loc, const char* name, const std::string& where) {
  if (H5Lexists(loc, name, H5P_DEFAULT) <= 0) fail(where, std::string("group ") + name + " missing");
  H5O_info_t info;
  if (H5Oget_info_by_name(loc, name, &info, H5P_DEFAULT) < 0 || info.type != H5O_TYPE_GROUP) {
    fail(where, std::string(name) + " is not a group");
  }
  Handle g(H5Gopen2(loc, name, H5P_DEFAULT), H5Gclose);
  if (!g.ok()) fail(where, std::string("cannot open group ") + name);
  return g;
}

std::vector<std::string> link_names(hid_t group) {
  std::vector<std::string> names;
  const auto collect = [](hid_t, const char* name, const H5L_info_t*, void* op) -> herr_t {
    static_cast<std::vector<std::string>*>(op)->push_back(name);
    return 0;
  };
  if (H5Literate(group, H5_INDEX_CRT_ORDER, H5_ITER_INC, nullptr, collect, &names) < 0 || names.empty()) {
    names.clear();
    H5Literate(group, H5_INDEX_NAME, H5_ITER_INC, nullptr, collect, &names);
  }
  return names;
}

std::uint64_t max_decoded_bytes(hid_t file) {
  hsize_t size = 0;
  if (H5Fget_filesize(file, &size) < 0) return 0;
  return static_cast<std::uint64_t>(size) * 1032u + (1u << 16);
}

std::vector<hsize_t> checked_extent(hid_t d, std::size_t element_size, const std::string& where) {
  Handle sp(H5Dget_space(d), H5Sclose);
  const int rank = sp.ok() ? H5Sget_simple_extent_ndims(sp.get()) : -1;
  if (rank < 0 || rank > 8) fail(where, "cannot read the dataset's shape");
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  if (rank > 0) H5Sget_simple_extent_dims(sp.get(), dims.data(), nullptr);
  Handle file(H5Iget_file_id(d), H5Fclose);
  const std::uint64_t limit = file.ok() ? max_decoded_bytes(file.get()) : 0;
  std::uint64_t n = 1;
  for (const hsize_t k : dims) {
    if (k != 0 && n > std::numeric_limits<std::uint64_t>::max() / k) n = std::numeric_limits<std::uint64_t>::max();
    else n *= k;
  }
  if (n != 0 && (n > limit / element_size)) {
    std::ostringstream os;
    os << "dataset claims " << n << " values, more than the file can hold (" << limit / element_size << " at most)";
    fail(where, os.str());
  }
  return dims;
}

template <typename T>
void write_vector(hid_t loc, const char* name, const std::vector<T>& v, const std::string& where) {
  const hid_t type = native_type<T>();
  hsize_t dims[1] = {v.size()};
  Handle sp(H5Screate_simple(1, dims, nullptr), H5Sclose);
  Handle d(H5Dcreate2(loc, name, type, sp.get(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
  if (!sp.ok() || !d.ok()) fail(where, std::string("cannot create dataset ") + name);
  if (!v.empty() && H5Dwrite(d.get(), type, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) {
    fail(where, std::string("cannot write dataset ") + name);
  }
}

template <typename T>
std::vector<T> read_vector(hid_t loc, const char* name, std::size_t expect, const std::string& where) {
  if (H5Lexists(loc, name, H5P_DEFAULT) <= 0) fail(where, std::string("missing dataset ") + name);
  Handle d(H5Dopen2(loc, name, H5P_DEFAULT), H5Dclose);
  if (!d.ok()) fail(where, std::string("cannot open dataset ") + name);
  Handle t(H5Dget_type(d.get()), H5Tclose);
  const H5T_class_t want = std::is_floating_point_v<T> ? H5T_FLOAT : H5T_INTEGER;
  if (!t.ok() || H5Tget_class(t.get()) != want) {
    fail(where, std::string("dataset ") + name + (want == H5T_FLOAT ? " is not floating-point" : " is not integer"));
  }
  if (want == H5T_INTEGER && H5Tget_size(t.get()) > sizeof(T)) {
    fail(where, std::string("dataset ") + name + " has " + std::to_string(8 * H5Tget_size(t.get())) +
                    "-bit integers, expected at most " + std::to_string(8 * sizeof(T)));
  }
  const std::vector<hsize_t> dims = checked_extent(d.get(), sizeof(T), where + ": " + name);
  if (dims.size() != 1) fail(where, std::string("dataset ") + name + " is not one-dimensional");
  if (dims[0] != expect) {
    std::ostringstream os;
    os << "dataset " << name << " has " << dims[0] << " values, expected " << expect;
    fail(where, os.str());
  }
  std::vector<T> v(expect);
  if (expect && H5Dread(d.get(), native_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) {
    fail(where, std::string("cannot read dataset ") + name);
  }
  return v;
}

template void write_vector<double>(hid_t, const char*, const std::vector<double>&, const std::string&);
template void write_vector<std::uint64_t>(hid_t, const char*, const std::vector<std::uint64_t>&, const std::string&);
template void write_vector<std::uint32_t>(hid_t, const char*, const std::vector<std::uint32_t>&, const std::string&);
template std::vector<double> read_vector<double>(hid_t, const char*, std::size_t, const std::string&);
template std::vector<std::uint64_t> read_vector<std::uint64_t>(hid_t, const char*, std::size_t, const std::string&);
template std::vector<std::uint32_t> read_vector<std::uint32_t>(hid_t, const char*, std::size_t, const std::string&);

// --- the scene -------------------------------------------------------------------

namespace {

// Every Scene field stored as one attribute of the same name.
#define GRANULAR_SCENE_DOUBLES(X)                                                                  \
  X(width) X(height) X(eps_d) X(delta_cut) X(mass) X(mu) X(mu_wall) X(tc) X(v_threshold)          \
  X(collapse_dt) X(p) X(inject_height) X(init_temperature) X(init_spacing) X(init_fill_height)
#define GRANULAR_SCENE_INTS(X) X(grains) X(collapse_count) X(sieve) X(inject_tries) X(seed) X(sync_every)
#define GRANULAR_SCENE_ENUMS(X) X(domain) X(init) X(collapse_model)
#define GRANULAR_SCENE_STRINGS(X) X(source) X(name) X(text) X(init_file)
// Keys absent from files written before they existed (init.kind = "compress", [rest]): read when present.
#define GRANULAR_SCENE_LATER_DOUBLES(X) X(init_packing_fraction) X(init_growth_rate) \
  X(rest_v_sleep) X(rest_t_sleep) X(rest_v_wake) X(rest_gap) X(rest_v_elastic) X(rest_v_min)
#define GRANULAR_SCENE_LATER_INTS(X) X(init_max_events) X(rest)
#define GRANULAR_SCENE_LATER_ENUMS(X) X(init_start)

// An integer attribute into a field of type T, refused when it does not fit.
template <typename T>
T read_int_field(hid_t g, const char* name, const std::string& where) {
  const std::uint64_t v = read_attr_u64(g, name, where);
  using U = typename std::conditional_t<std::is_enum_v<T>, std::underlying_type<T>, std::type_identity<T>>::type;
  using W = std::conditional_t<std::is_same_v<U, bool>, std::uint8_t, U>;
  const std::uint64_t max = std::is_same_v<U, bool> ? 1 : static_cast<std::uint64_t>(std::numeric_limits<W>::max());
  if (v > max) fail(where, std::string("attribute ") + name + " = " + std::to_string(v) + " is out of range");
  return static_cast<T>(static_cast<W>(v));
}

const char* domain_name(DomainKind d) {
  return d == DomainKind::kChute ? "chute" : d == DomainKind::kPeriodic ? "periodic" : "box";
}

}  // namespace

void write_scene_attrs(hid_t g, const Scene& s, const std::string& where) {
#define W_D(f) write_attr_double(g, #f, static_cast<double>(s.f), where);
#define W_I(f) write_attr_u64(g, #f, static_cast<std::uint64_t>(s.f), where);
#define W_S(f) write_attr_string(g, #f, s.f, where);
  GRANULAR_SCENE_DOUBLES(W_D)
  GRANULAR_SCENE_INTS(W_I)
  GRANULAR_SCENE_ENUMS(W_I)
  GRANULAR_SCENE_STRINGS(W_S)
  GRANULAR_SCENE_LATER_DOUBLES(W_D)
  GRANULAR_SCENE_LATER_INTS(W_I)
  GRANULAR_SCENE_LATER_ENUMS(W_I)
#undef W_D
#undef W_I
#undef W_S
  write_attr_double(g, "gravity_x", s.gravity.x, where);
  write_attr_double(g, "gravity_y", s.gravity.y, where);
  write_attr_double(g, "inject_velocity_x", s.inject_velocity.x, where);
  write_attr_double(g, "inject_velocity_y", s.inject_velocity.y, where);
  write_attr_string(g, "domain_name", domain_name(s.domain), where);  // for readers without the enum
}

Scene read_scene_attrs(hid_t g, const std::string& where) {
  Scene s;
#define R_D(f) s.f = read_attr_double(g, #f, where);
#define R_I(f) s.f = read_int_field<decltype(s.f)>(g, #f, where);
#define R_S(f) s.f = read_attr_string(g, #f, where);
#define R_LD(f) if (has_attr(g, #f)) R_D(f)
#define R_LI(f) if (has_attr(g, #f)) R_I(f)
  GRANULAR_SCENE_DOUBLES(R_D)
  GRANULAR_SCENE_INTS(R_I)
  GRANULAR_SCENE_ENUMS(R_I)
  GRANULAR_SCENE_STRINGS(R_S)
  GRANULAR_SCENE_LATER_DOUBLES(R_LD)
  GRANULAR_SCENE_LATER_INTS(R_LI)
  GRANULAR_SCENE_LATER_ENUMS(R_LI)
#undef R_D
#undef R_I
#undef R_S
#undef R_LD
#undef R_LI
  s.gravity = {read_attr_double(g, "gravity_x", where), read_attr_double(g, "gravity_y", where)};
  s.inject_velocity = {read_attr_double(g, "inject_velocity_x", where), read_attr_double(g, "inject_velocity_y", where)};
  try {
    validate(s);
  } catch (const std::exception& e) {
    fail(where, std::string("stored scene is invalid: ") + e.what());
  }
  return s;
}

// --- files in memory -----------------------------------------------------------

Handle create_memory_file(const std::string& where, bool track_order) {
  Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  if (!fapl.ok() || H5Pset_fapl_core(fapl.get(), 1 << 20, 0) < 0) fail(where, "cannot set up the file in memory");
  Handle fcpl(H5Pcreate(H5P_FILE_CREATE), H5Pclose);
  if (track_order) H5Pset_link_creation_order(fcpl.get(), H5P_CRT_ORDER_TRACKED | H5P_CRT_ORDER_INDEXED);
  // The name only identifies the in-memory file (no backing store).
  Handle f(H5Fcreate(where.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()), H5Fclose);
  if (!f.ok()) fail(where, "cannot create the file (in memory)");
  return f;
}

std::vector<char> take_image(Handle& file, const std::string& where) {
  if (H5Fflush(file.get(), H5F_SCOPE_GLOBAL) < 0) fail(where, "cannot flush the file (in memory)");
  const ssize_t size = H5Fget_file_image(file.get(), nullptr, 0);
  if (size <= 0) fail(where, "cannot take the file image");
  std::vector<char> image(static_cast<std::size_t>(size));
  if (H5Fget_file_image(file.get(), image.data(), image.size()) != size) fail(where, "cannot take the file image");
  if (!file.close()) fail(where, "cannot close the file (in memory)");
  return image;
}

Handle open_image(std::string_view bytes, const std::string& where) {
  Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose);
  if (!fapl.ok() || H5Pset_fapl_core(fapl.get(), 1 << 20, 0) < 0 ||
      H5Pset_file_image(fapl.get(), const_cast<char*>(bytes.data()), bytes.size()) < 0) {
    fail(where, "cannot set up the file in memory");
  }
  Handle f(H5Fopen(where.c_str(), H5F_ACC_RDONLY, fapl.get()), H5Fclose);
  if (!f.ok()) fail(where, "not an HDF5 file (or truncated)");
  return f;
}

}  // namespace granular::detail
