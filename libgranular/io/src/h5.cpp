// granular::io — the small HDF5 layer (h5.hpp).
#include "h5.hpp"

#include "granular/version.hpp"

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <type_traits>
#include <variant>

#include "granular/scene_fields.hpp"

namespace granular::detail {

void fail(const std::string& where, const std::string& what) { throw std::runtime_error(where + ": " + what); }

Silence::Silence() {
  H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
}
Silence::~Silence() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }

namespace {

std::vector<std::string> read_strings(hid_t a, hid_t t, hid_t sp, const char* name, const std::string& where);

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

namespace {

// The one string type of every file written: variable-length UTF-8.
Handle utf8_string_type() {
  Handle t(H5Tcopy(H5T_C_S1), H5Tclose);
  if (t.ok()) {
    H5Tset_size(t.get(), H5T_VARIABLE);
    H5Tset_cset(t.get(), H5T_CSET_UTF8);
  }
  return t;
}

}  // namespace

void write_attr_string(hid_t loc, const char* name, const std::string& v, const std::string& where) {
  const Handle t = utf8_string_type();
  if (!t.ok()) fail(where, std::string("cannot write attribute ") + name);
  const char* p = v.c_str();
  write_attr(loc, name, t.get(), t.get(), &p, where);
}

void write_attr_strings(hid_t loc, const char* name, const std::vector<std::string>& v, const std::string& where) {
  if (H5Aexists(loc, name) > 0) H5Adelete(loc, name);
  const Handle t = utf8_string_type();
  hsize_t dims[1] = {v.size()};
  Handle sp(H5Screate_simple(1, dims, nullptr), H5Sclose);
  Handle a(t.ok() && sp.ok() ? H5Acreate2(loc, name, t.get(), sp.get(), H5P_DEFAULT, H5P_DEFAULT) : -1, H5Aclose);
  std::vector<const char*> p;
  for (const std::string& x : v) p.push_back(x.c_str());
  if (!a.ok() || (!p.empty() && H5Awrite(a.get(), t.get(), p.data()) < 0)) {
    fail(where, std::string("cannot write attribute ") + name);
  }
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
  Handle sp(H5Aget_space(a.get()), H5Sclose);
  return read_strings(a.get(), t.get(), sp.get(), name, where).at(0);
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

namespace {

// Every element of a string attribute (scalar or 1-D, variable- or
// fixed-length), bounded before anything is allocated.
std::vector<std::string> read_strings(hid_t a, hid_t t, hid_t sp, const char* name, const std::string& where) {
  const hssize_t n = H5Sget_simple_extent_npoints(sp);
  if (n < 0 || n > (1 << 20)) fail(where, std::string("attribute ") + name + " has an impossible size");
  std::vector<std::string> out(static_cast<std::size_t>(n));
  if (n == 0) return out;
  if (H5Tis_variable_str(t) > 0) {
    Handle mt(H5Tcopy(H5T_C_S1), H5Tclose);
    H5Tset_size(mt.get(), H5T_VARIABLE);
    H5Tset_cset(mt.get(), H5Tget_cset(t));
    std::vector<char*> p(out.size(), nullptr);
    if (H5Aread(a, mt.get(), p.data()) < 0) fail(where, std::string("cannot read attribute ") + name);
    for (std::size_t k = 0; k < p.size(); ++k) {
      if (p[k] != nullptr) out[k] = p[k];
      H5free_memory(p[k]);
    }
    return out;
  }
  const std::size_t len = H5Tget_size(t);
  if (len == 0 || len > (std::size_t{1} << 30) / out.size()) {
    fail(where, std::string("attribute ") + name + " has an impossible length");
  }
  std::string buf(len * out.size(), '\0');
  Handle mt(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(mt.get(), len);
  if (H5Aread(a, mt.get(), buf.data()) < 0) fail(where, std::string("cannot read attribute ") + name);
  for (std::size_t k = 0; k < out.size(); ++k) {
    const char* p = buf.data() + k * len;
    out[k].assign(p, strnlen(p, len));
  }
  return out;
}

bool is_integer_text(std::string_view s) {
  std::size_t k = s.size() > 0 && s[0] == '-' ? 1 : 0;
  if (k == s.size()) return false;
  if (s[k] == '0' && s.size() > k + 1) return false;  // leading zeros: a label, not a number
  if (k == 1 && s == "-0") return false;
  for (std::size_t i = k; i < s.size(); ++i) {
    if (s[i] < '0' || s[i] > '9') return false;
  }
  return true;
}

bool is_float_text(std::string_view s, double* out = nullptr) {
  if (s.empty() || s.find_first_of(".eE") == std::string_view::npos) return false;
  if (s.find_first_not_of("0123456789+-.eE") != std::string_view::npos) return false;
  double v = 0;
  const char* b = s.data();
  const char* e = b + s.size();
  if (*b == '+') ++b;
  const auto r = std::from_chars(b, e, v);
  if (r.ec != std::errc() || r.ptr != e || !std::isfinite(v)) return false;
  if (out != nullptr) *out = v;
  return true;
}

std::vector<std::string_view> split_commas(std::string_view s) {
  std::vector<std::string_view> out;
  std::size_t from = 0;
  while (true) {
    const std::size_t to = s.find(',', from);
    out.push_back(s.substr(from, to == std::string_view::npos ? std::string_view::npos : to - from));
    if (to == std::string_view::npos) return out;
    from = to + 1;
  }
}

bool fits_int64(std::string_view s) {
  std::int64_t v = 0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

bool fits_uint64(std::string_view s) {
  std::uint64_t v = 0;
  const auto r = std::from_chars(s.data(), s.data() + s.size(), v);
  return r.ec == std::errc() && r.ptr == s.data() + s.size();
}

// h5py's boolean: an 8-bit enum FALSE = 0, TRUE = 1.
Handle bool_type() {
  Handle t(H5Tenum_create(H5T_NATIVE_INT8), H5Tclose);
  std::int8_t f = 0, tr = 1;
  if (t.ok()) {
    H5Tenum_insert(t.get(), "FALSE", &f);
    H5Tenum_insert(t.get(), "TRUE", &tr);
  }
  return t;
}

template <typename T>
void write_attr_array(hid_t loc, const char* name, hid_t file_type, hid_t mem_type, const std::vector<T>& v,
                      const std::string& where) {
  if (H5Aexists(loc, name) > 0) H5Adelete(loc, name);
  hsize_t dims[1] = {v.size()};
  Handle sp(H5Screate_simple(1, dims, nullptr), H5Sclose);
  Handle a(sp.ok() ? H5Acreate2(loc, name, file_type, sp.get(), H5P_DEFAULT, H5P_DEFAULT) : -1, H5Aclose);
  if (!a.ok() || H5Awrite(a.get(), mem_type, v.data()) < 0) fail(where, std::string("cannot write attribute ") + name);
}

}  // namespace

std::vector<std::string> read_attr_strings(hid_t loc, const char* name, const std::string& where) {
  if (!has_attr(loc, name)) fail(where, std::string("missing attribute ") + name);
  Handle a(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
  Handle t(a.ok() ? H5Aget_type(a.get()) : -1, H5Tclose);
  Handle sp(a.ok() ? H5Aget_space(a.get()) : -1, H5Sclose);
  if (!a.ok() || !t.ok() || !sp.ok()) fail(where, std::string("cannot read attribute ") + name);
  if (H5Tget_class(t.get()) != H5T_STRING) fail(where, std::string("attribute ") + name + " is not a string");
  if (H5Sget_simple_extent_ndims(sp.get()) > 1)
    fail(where, std::string("attribute ") + name + " is not one-dimensional");
  return read_strings(a.get(), t.get(), sp.get(), name, where);
}

std::string number_text(double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

ValueType value_type(std::string_view text) {
  if (text == "true" || text == "false") return ValueType::kBool;
  if (is_integer_text(text)) {
    if (fits_int64(text)) return ValueType::kInt;
    if (fits_uint64(text)) return ValueType::kUInt;
    return ValueType::kString;
  }
  if (is_float_text(text)) return ValueType::kFloat;
  if (text.find(',') == std::string_view::npos) return ValueType::kString;
  bool all_int = true;
  for (const std::string_view item : split_commas(text)) {
    if (is_integer_text(item) && fits_int64(item)) continue;
    if (!is_float_text(item)) return ValueType::kString;
    all_int = false;
  }
  return all_int ? ValueType::kIntList : ValueType::kFloatList;
}

namespace {

// `text` as a double (digits, or a float's text); false if it is neither.
bool number_of(std::string_view text, double* out) {
  if (is_float_text(text, out)) return true;
  if (!is_integer_text(text)) return false;
  const char* b = text.data() + (text.starts_with('+') ? 1 : 0);
  return std::from_chars(b, text.data() + text.size(), *out).ec == std::errc();
}

}  // namespace

void write_attr_typed(hid_t loc, const char* name, const std::string& text, ValueType type, const std::string& where) {
  const auto wrong = [&](const char* what) {
    fail(where, std::string("attribute ") + name + " = \"" + text + "\": not " + what);
  };
  if (text.empty() && (type == ValueType::kIntList || type == ValueType::kFloatList)) {
    return write_attr_string(loc, name, text, where);  // an empty list
  }
  switch (type) {
    case ValueType::kString:
      return write_attr_string(loc, name, text, where);
    case ValueType::kBool: {
      if (text != "true" && text != "false") wrong("a boolean");
      const Handle t = bool_type();
      const std::int8_t v = text == "true" ? 1 : 0;
      if (!t.ok()) fail(where, std::string("cannot write attribute ") + name);
      return write_attr(loc, name, t.get(), t.get(), &v, where);
    }
    case ValueType::kInt: {
      std::int64_t v = 0;
      if (!is_integer_text(text) || !fits_int64(text)) wrong("a 64-bit integer");
      std::from_chars(text.data() + (text.starts_with('+') ? 1 : 0), text.data() + text.size(), v);
      return write_attr(loc, name, H5T_STD_I64LE, H5T_NATIVE_INT64, &v, where);
    }
    case ValueType::kUInt: {
      std::uint64_t v = 0;
      if (!is_integer_text(text) || !fits_uint64(text)) wrong("an unsigned 64-bit integer");
      std::from_chars(text.data() + (text.starts_with('+') ? 1 : 0), text.data() + text.size(), v);
      return write_attr(loc, name, H5T_STD_U64LE, H5T_NATIVE_UINT64, &v, where);
    }
    case ValueType::kFloat: {
      double v = 0;
      if (!number_of(text, &v)) wrong("a number");
      return write_attr(loc, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &v, where);
    }
    case ValueType::kIntList: {
      std::vector<std::int64_t> v;
      for (const std::string_view item : split_commas(text)) {
        std::int64_t x = 0;
        if (!is_integer_text(item) || !fits_int64(item)) wrong("a list of 64-bit integers");
        std::from_chars(item.data() + (item.starts_with('+') ? 1 : 0), item.data() + item.size(), x);
        v.push_back(x);
      }
      return write_attr_array(loc, name, H5T_STD_I64LE, H5T_NATIVE_INT64, v, where);
    }
    case ValueType::kFloatList: {
      std::vector<double> v;
      for (const std::string_view item : split_commas(text)) {
        double x = 0;
        if (!number_of(item, &x)) wrong("a list of numbers");
        v.push_back(x);
      }
      return write_attr_array(loc, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, v, where);
    }
  }
}

void write_attr_value(hid_t loc, const char* name, const std::string& text, const std::string& where) {
  write_attr_typed(loc, name, text, value_type(text), where);
}

namespace {

// The `count` values of an integer attribute `a`, read as `memtype` (T), in decimal.
template <class T>
std::vector<std::string> integer_attr_items(hid_t a, hid_t memtype, std::size_t count, const char* name,
                                            const std::string& where) {
  std::vector<T> v(count);
  if (count && H5Aread(a, memtype, v.data()) < 0) fail(where, std::string("cannot read attribute ") + name);
  std::vector<std::string> items;
  for (const T x : v) items.push_back(std::to_string(x));
  return items;
}

}  // namespace

std::string read_attr_text(hid_t loc, const char* name, const std::string& where) {
  if (!has_attr(loc, name)) fail(where, std::string("missing attribute ") + name);
  Handle a(H5Aopen(loc, name, H5P_DEFAULT), H5Aclose);
  Handle t(a.ok() ? H5Aget_type(a.get()) : -1, H5Tclose);
  Handle sp(a.ok() ? H5Aget_space(a.get()) : -1, H5Sclose);
  if (!a.ok() || !t.ok() || !sp.ok()) fail(where, std::string("cannot read attribute ") + name);
  const int rank = H5Sget_simple_extent_ndims(sp.get());
  const hssize_t n = H5Sget_simple_extent_npoints(sp.get());
  if (rank < 0 || rank > 1 || n < 0 || n > (1 << 20)) {
    fail(where, std::string("attribute ") + name + " is neither a scalar nor a short list");
  }
  const std::size_t count = static_cast<std::size_t>(n);
  const auto join = [](const std::vector<std::string>& items) {
    std::string s;
    for (std::size_t k = 0; k < items.size(); ++k) s += (k ? "," : "") + items[k];
    return s;
  };
  switch (H5Tget_class(t.get())) {
    case H5T_STRING: {
      if (rank != 0) fail(where, std::string("attribute ") + name + " is a list of strings, expected one value");
      return read_strings(a.get(), t.get(), sp.get(), name, where).at(0);
    }
    case H5T_ENUM: {
      // A boolean (h5py's enum FALSE = 0, TRUE = 1); other enums are refused.
      std::int8_t v = 0;
      Handle base(H5Tget_super(t.get()), H5Tclose);
      if (rank != 0 || H5Tget_nmembers(t.get()) != 2 || !base.ok() || H5Tget_size(base.get()) != 1 ||
          H5Aread(a.get(), H5T_NATIVE_INT8, &v) < 0) {
        fail(where, std::string("attribute ") + name + " is an enumeration that is not a boolean");
      }
      return v != 0 ? "true" : "false";
    }
    case H5T_INTEGER:
      return join(H5Tget_sign(t.get()) == H5T_SGN_NONE
                      ? integer_attr_items<std::uint64_t>(a.get(), H5T_NATIVE_UINT64, count, name, where)
                      : integer_attr_items<std::int64_t>(a.get(), H5T_NATIVE_INT64, count, name, where));
    case H5T_FLOAT: {
      std::vector<double> v(count);
      if (count && H5Aread(a.get(), H5T_NATIVE_DOUBLE, v.data()) < 0)
        fail(where, std::string("cannot read attribute ") + name);
      std::vector<std::string> items;
      for (const double x : v) items.push_back(number_text(x));
      return join(items);
    }
    default:
      fail(where, std::string("attribute ") + name + " is not a number, a boolean or a string");
  }
}

// --- H5MD -----------------------------------------------------------------------

std::string default_author() {
  const char* user = std::getenv("USER");
  return user != nullptr && *user != '\0' ? user : "unknown";
}

Handle write_h5md(hid_t file, const std::string& author, const std::string& where) {
  Handle h5md = create_group(file, "h5md", where);
  write_attr_array(h5md.get(), "version", H5T_STD_I32LE, H5T_NATIVE_INT32, std::vector<std::int32_t>{1, 1}, where);
  {
    const Handle a = create_group(h5md.get(), "author", where);
    write_attr_string(a.get(), "name", author.empty() ? default_author() : author, where);
  }
  {
    const Handle c = create_group(h5md.get(), "creator", where);
    write_attr_string(c.get(), "name", "granular", where);
    write_attr_string(c.get(), "version", kVersion, where);
  }
  return h5md;
}

// --- file kinds -----------------------------------------------------------------

Kind kind_of(hid_t file) {
  const Silence quiet;
  if (has_attr(file, "format")) {
    std::string format;
    try {
      format = read_attr_string(file, "format", "");
    } catch (const std::runtime_error&) {
      return Kind::kOther;
    }
    if (format == "granular-results") return Kind::kResults;
    if (format == "granular-checkpoint") return Kind::kCheckpoint;
  }
  if (H5Lexists(file, "h5md", H5P_DEFAULT) > 0 && H5Lexists(file, "h5md/modules", H5P_DEFAULT) > 0 &&
      H5Lexists(file, "h5md/modules/granular_events", H5P_DEFAULT) > 0) {
    return Kind::kStream;
  }
  return Kind::kOther;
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
    if (k != 0 && n > std::numeric_limits<std::uint64_t>::max() / k)
      n = std::numeric_limits<std::uint64_t>::max();
    else
      n *= k;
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

// One attribute per Scene field (scene_fields(): named after the member; a
// Vec2 as NAME_x, NAME_y; integers, enums and booleans as u64), and
// domain_name for readers without the enum.
void write_scene_attrs(hid_t g, const Scene& s, const std::string& where) {
  for (const SceneField& f : scene_fields()) {
    const std::string name(f.attr);
    std::visit(
        [&](auto m) {
          using T = std::remove_cvref_t<decltype(s.*m)>;
          if constexpr (std::is_same_v<T, double>) {
            write_attr_double(g, name.c_str(), s.*m, where);
          } else if constexpr (std::is_same_v<T, Vec2>) {
            write_attr_double(g, (name + "_x").c_str(), (s.*m).x, where);
            write_attr_double(g, (name + "_y").c_str(), (s.*m).y, where);
          } else if constexpr (std::is_same_v<T, std::string>) {
            write_attr_string(g, name.c_str(), s.*m, where);
          } else {
            write_attr_u64(g, name.c_str(), static_cast<std::uint64_t>(s.*m), where);
          }
        },
        f.member);
  }
  write_attr_string(g, "domain_name", domain_name(s.domain), where);
}

// The scene write_scene_attrs stored, validated; a field added later (f.later)
// keeps its default when a file written before it lacks the attribute.
Scene read_scene_attrs(hid_t g, const std::string& where) {
  Scene s;
  for (const SceneField& f : scene_fields()) {
    const std::string name(f.attr);
    std::visit(
        [&](auto m) {
          using T = std::remove_cvref_t<decltype(s.*m)>;
          if constexpr (std::is_same_v<T, Vec2>) {
            s.*m = {read_attr_double(g, (name + "_x").c_str(), where),
                    read_attr_double(g, (name + "_y").c_str(), where)};
          } else {
            if (f.later && !has_attr(g, name.c_str())) return;
            if constexpr (std::is_same_v<T, double>) {
              s.*m = read_attr_double(g, name.c_str(), where);
            } else if constexpr (std::is_same_v<T, std::string>) {
              s.*m = read_attr_string(g, name.c_str(), where);
            } else {
              s.*m = read_int_field<T>(g, name.c_str(), where);
            }
          }
        },
        f.member);
  }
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
