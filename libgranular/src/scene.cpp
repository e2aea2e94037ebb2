// granular — reading and validating scenes (docs/scenes.md lists every key).
//
// Every error is a SceneError with a one-line message
//
//     FILE: KEY = VALUE: CONSTRAINT
//
// parse_scene() handles syntax, unknown tables/keys, types and enum names;
// validate() holds every value constraint, so Scenes built in code are checked
// the same way as Scenes read from TOML.
#include "granular/scene.hpp"

#include "granular/scene_fields.hpp"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <numbers>
#include <optional>
#include <span>
#include <sstream>
#include <string>
#include <string_view>
#include <system_error>
#include <type_traits>
#include <variant>
#include <vector>

#include "toml_checked.hpp"  // toml++ built with checks that throw (no assert, no UB on any text)

namespace granular {
namespace {

constexpr int kMaxGrains = 50'000'000;
constexpr double kMinDiameter = 0.2;
constexpr double kMaxPacking = 0.9069;  // hexagonal close packing of equal disks, pi / sqrt(12)

// Bounds on what a scene may ask of the engine (docs/reliability.md, "Bounds").
constexpr std::uintmax_t kMaxSceneBytes = 16u << 20;    // a scene file: 16 MiB
constexpr std::uintmax_t kInitFileBytesPerGrain = 256;  // init.file: 256 bytes per grain
constexpr std::uintmax_t kInitFileSlack = 1u << 20;     //   + 1 MiB (comments)
// The diameter redraw loop accepts erf(delta_cut / sqrt 2) of its draws:
// at least 1 in 1000 (erf(0.0013 / sqrt 2) = 1.04e-3).
constexpr double kMinDeltaCut = 1.3e-3;
// The engine's cell grid: (width / d_max) x (height / d_max) cells, indexed
// by 32-bit numbers (and each side by an int). Memory grows with the grains,
// not the cells, once the grid has more than 4 cells per grain (CellLists).
constexpr double kMaxCells = 2e9;
// Speeds squared (energies per unit mass): squares of sums of energies over
// 1e9 events stay finite when each is <= 1e100.
constexpr double kMaxSpeed2 = 1e100;

// ---------------------------------------------------------------------------
// formatting
// ---------------------------------------------------------------------------

// Shortest round-trip representation: 50, -3, 1.5, 1e-4, nan, inf.
std::string fmt(double v) {
  char buf[64];
  auto res = std::to_chars(buf, buf + sizeof buf, v);
  std::string s(buf, res.ptr);
  // "1e-04" -> "1e-4", "1e+20" -> "1e20"
  if (auto e = s.find('e'); e != std::string::npos) {
    std::string mant = s.substr(0, e);
    std::string exp = s.substr(e + 1);
    bool neg = !exp.empty() && exp[0] == '-';
    if (!exp.empty() && (exp[0] == '-' || exp[0] == '+')) exp.erase(0, 1);
    while (exp.size() > 1 && exp[0] == '0') exp.erase(0, 1);
    s = mant + "e" + (neg ? "-" : "") + exp;
  }
  return s;
}

// Derived quantities (bounds, areas): 10 significant digits, so 3 * 2.3 reads 6.9.
std::string fmt_derived(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

std::string fmt(Vec2 v) {
  std::string out = "[";
  out.append(fmt(v.x)).append(", ").append(fmt(v.y)).append("]");
  return out;
}

std::string quote(std::string_view s) {
  std::string out = "\"";
  for (char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\r':
        out += "\\r";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(static_cast<unsigned char>(c)));
          out += buf;
        } else {
          out += c;
        }
    }
  }
  out += '"';
  return out;
}

// A TOML value as it would be written in the file (one line).
std::string fmt_node(const toml::node& n) {
  if (auto* s = n.as_string()) return quote(s->get());
  if (auto* i = n.as_integer()) return std::to_string(i->get());
  if (auto* f = n.as_floating_point()) {
    std::string s = fmt(f->get());
    if (s.find_first_not_of("-0123456789") == std::string::npos) s += ".0";
    return s;
  }
  if (auto* b = n.as_boolean()) return b->get() ? "true" : "false";
  if (auto* a = n.as_array()) {
    std::string out = "[";
    bool first = true;
    for (const auto& e : *a) {
      if (!first) out += ", ";
      first = false;
      out += fmt_node(e);
    }
    return out + "]";
  }
  if (auto* t = n.as_table()) {
    std::string out = "{";
    bool first = true;
    for (const auto& [k, v] : *t) {
      out += first ? " " : ", ";
      first = false;
      out += std::string(k.str()) + " = " + fmt_node(v);
    }
    return out + (first ? "}" : " }");
  }
  std::ostringstream os;  // date, time, date-time
  n.visit([&](const auto& v) {
    if constexpr (toml::is_date<decltype(v)> || toml::is_time<decltype(v)> || toml::is_date_time<decltype(v)>) {
      os << v;
    }
  });
  return os.str();
}

std::string one_line(std::string_view s) {
  std::string out(s);
  for (char& c : out)
    if (c == '\n' || c == '\r') c = ' ';
  return out;
}

[[noreturn]] void fail(const std::string& source, std::string_view key, const std::string& value,
                       std::string_view constraint) {
  std::string msg = source;
  msg += ": ";
  msg += key;
  msg += " = ";
  msg += value;
  msg += ": ";
  msg += constraint;
  throw SceneError(one_line(msg));
}

const char* domain_name(DomainKind k) {
  switch (k) {
    case DomainKind::kChute:
      return "chute";
    case DomainKind::kPeriodic:
      return "periodic";
    case DomainKind::kBox:
      return "box";
  }
  return "?";
}

const char* init_name(InitKind k) {
  switch (k) {
    case InitKind::kLattice:
      return "lattice";
    case InitKind::kRandom:
      return "random";
    case InitKind::kFile:
      return "file";
    case InitKind::kCompress:
      return "compress";
  }
  return "?";
}

// ---------------------------------------------------------------------------
// schema
// ---------------------------------------------------------------------------

struct TableSchema {
  std::string_view name;
  std::vector<std::string_view> keys;
};

// The tables and keys a scene file may hold: scene_fields() in its order.
const std::vector<TableSchema>& schema() {
  static const std::vector<TableSchema> s = [] {
    std::vector<TableSchema> out;
    for (const SceneField& f : scene_fields()) {
      if (f.table.empty()) continue;
      if (out.empty() || out.back().name != f.table) out.push_back({f.table, {}});
      out.back().keys.push_back(f.key);
    }
    return out;
  }();
  return s;
}

std::string join(const std::vector<std::string_view>& v) {
  std::string out;
  for (const auto& s : v) {
    if (!out.empty()) out += ", ";
    out += s;
  }
  return out;
}

std::vector<std::string_view> table_names() {
  std::vector<std::string_view> names;
  for (const auto& t : schema()) names.push_back(t.name);
  return names;
}

// Refuses unknown tables, unknown keys and known tables given as plain values.
void check_known(const toml::table& root, const std::string& source) {
  for (const auto& [k, v] : root) {
    const std::string key(k.str());
    const TableSchema* ts = nullptr;
    for (const auto& t : schema())
      if (t.name == key) ts = &t;
    if (ts == nullptr) {
      throw SceneError(one_line(source + ": " + key + ": unknown " + (v.is_table() ? "table" : "key") +
                                " (known tables: " + join(table_names()) + ")"));
    }
    const toml::table* tbl = v.as_table();
    if (tbl == nullptr) fail(source, key, fmt_node(v), "must be a table [" + key + "]");
    for (const auto& [k2, v2] : *tbl) {
      const std::string key2(k2.str());
      bool known = false;
      for (const auto& name : ts->keys)
        if (name == key2) known = true;
      if (!known) {
        throw SceneError(one_line(source + ": " + key + "." + key2 + ": unknown key (known: " + join(ts->keys) + ")"));
      }
    }
  }
}

// Typed access to [table] key with messages naming "table.key".
class Reader {
 public:
  Reader(const toml::table& root, const std::string& source) : root_(root), source_(source) {}

  bool has_table(std::string_view table) const { return root_.get_as<toml::table>(table) != nullptr; }

  const toml::node* node(std::string_view table, std::string_view key) const {
    const toml::table* t = root_.get_as<toml::table>(table);
    return t == nullptr ? nullptr : t->get(key);
  }

  std::string name(std::string_view table, std::string_view key) const {
    return std::string(table) + "." + std::string(key);
  }

  void get(std::string_view table, std::string_view key, double& out) const {
    const toml::node* n = node(table, key);
    if (n == nullptr) return;
    if (!n->is_number()) fail(source_, name(table, key), fmt_node(*n), "must be a number");
    out = *n->value<double>();
  }

  void get(std::string_view table, std::string_view key, bool& out) const {
    const toml::node* n = node(table, key);
    if (n == nullptr) return;
    if (!n->is_boolean()) fail(source_, name(table, key), fmt_node(*n), "must be true or false");
    out = n->as_boolean()->get();
  }

  void get(std::string_view table, std::string_view key, std::string& out) const {
    const toml::node* n = node(table, key);
    if (n == nullptr) return;
    if (!n->is_string()) fail(source_, name(table, key), fmt_node(*n), "must be a string");
    out = n->as_string()->get();
  }

  void get(std::string_view table, std::string_view key, Vec2& out) const {
    const toml::node* n = node(table, key);
    if (n == nullptr) return;
    const toml::array* a = n->as_array();
    if (a == nullptr || a->size() != 2 || !(*a)[0].is_number() || !(*a)[1].is_number())
      fail(source_, name(table, key), fmt_node(*n), "must be an array of 2 numbers [x, y]");
    out = Vec2{*(*a)[0].value<double>(), *(*a)[1].value<double>()};
  }

  // Integers: the raw 64-bit value, refused outside [lo, hi] (validate() checks
  // the same bounds again; here they guard the narrowing).
  std::optional<std::int64_t> integer(std::string_view table, std::string_view key, std::int64_t lo,
                                      std::int64_t hi) const {
    const toml::node* n = node(table, key);
    if (n == nullptr) return std::nullopt;
    if (!n->is_integer()) fail(source_, name(table, key), fmt_node(*n), "must be an integer");
    const std::int64_t v = n->as_integer()->get();
    if (v < lo) fail(source_, name(table, key), std::to_string(v), "must be >= " + std::to_string(lo));
    if (v > hi) fail(source_, name(table, key), std::to_string(v), "must be <= " + std::to_string(hi));
    return v;
  }

  template <typename E>
  void get_enum(std::string_view table, std::string_view key, E& out) const {
    const auto& choices = EnumNames<E>::kNames;
    const toml::node* n = node(table, key);
    if (n == nullptr) return;
    std::vector<std::string_view> names;
    for (const auto& c : choices) names.push_back(c.first);
    if (!n->is_string()) fail(source_, name(table, key), fmt_node(*n), "must be a string, one of " + join(names));
    const std::string& s = n->as_string()->get();
    for (const auto& c : choices) {
      if (c.first == s) {
        out = c.second;
        return;
      }
    }
    fail(source_, name(table, key), quote(s), "must be one of " + join(names));
  }

 private:
  const toml::table& root_;
  const std::string& source_;
};

// ---------------------------------------------------------------------------
// validation helpers
// ---------------------------------------------------------------------------

class Checker {
 public:
  explicit Checker(const std::string& source) : source_(source) {}

  [[noreturn]] void fail(std::string_view key, const std::string& value, std::string_view c) const {
    granular::fail(source_, key, value, c);
  }
  void finite(std::string_view key, double v) const {
    if (!std::isfinite(v)) fail(key, fmt(v), "must be finite");
  }
  void finite(std::string_view key, Vec2 v) const {
    if (!std::isfinite(v.x) || !std::isfinite(v.y)) fail(key, fmt(v), "must be finite");
  }
  void gt(std::string_view key, double v, double lo) const {
    finite(key, v);
    if (!(v > lo)) fail(key, fmt(v), "must be > " + fmt(lo));
  }
  void ge(std::string_view key, double v, double lo) const {
    finite(key, v);
    if (!(v >= lo)) fail(key, fmt(v), "must be >= " + fmt(lo));
  }
  void ge(std::string_view key, std::int64_t v, std::int64_t lo) const {
    if (v < lo) fail(key, std::to_string(v), "must be >= " + std::to_string(lo));
  }
  void le(std::string_view key, std::int64_t v, std::int64_t hi) const {
    if (v > hi) fail(key, std::to_string(v), "must be <= " + std::to_string(hi));
  }
  // closed or half-open intervals: lo_open -> (lo, hi]
  void in(std::string_view key, double v, double lo, double hi, bool lo_open) const {
    finite(key, v);
    const bool ok = (lo_open ? v > lo : v >= lo) && v <= hi;
    if (!ok) fail(key, fmt(v), std::string("must be in ") + (lo_open ? "(" : "[") + fmt(lo) + ", " + fmt(hi) + "]");
  }

 private:
  const std::string& source_;
};

// init.kind = "compress": the growth keys, and the target against the scene's
// geometry. The grains are grown to their final diameters (the diameter rule),
// so the target is the area fraction those diameters fill: in a periodic or
// box domain that is fixed by grains.count and the domain (the key, when
// given, must agree with it to within half a grain); in a chute the growth
// region [-W/2, W/2] x [0, h] is chosen so the grains fill it to the target.
void validate_compress(const Scene& s, const Checker& c) {
  c.finite("init.packing_fraction", s.init_packing_fraction);
  if (s.init_packing_fraction < 0.0 || !(s.init_packing_fraction < kMaxPacking)) {
    c.fail("init.packing_fraction", fmt(s.init_packing_fraction),
           "must be >= 0 (0: the domain's own fraction) and < 0.9069 = pi/sqrt(12), the densest packing of disks "
           "(hexagonal); grown from a random start, polydisperse or walled packings jam below it");
  }
  c.in("init.growth_rate", s.init_growth_rate, 0.0, 1.0, true);
  if (s.init_max_events < 1) c.fail("init.max_events", std::to_string(s.init_max_events), "must be >= 1");
  const double mean_area = std::numbers::pi * (1.0 + s.eps_d * s.eps_d / 4.0);
  const double area = mean_area * s.grains;
  const double eta = s.init_packing_fraction;
  if (s.domain == DomainKind::kChute) {
    if (!(eta > 0.0)) {
      c.fail("init.packing_fraction", fmt(eta),
             "must be given (> 0) for a chute: the grains are grown in [-W/2, W/2] x [0, h], h = count * mean grain "
             "area / (packing_fraction * width)");
    }
    const double h = area / (eta * s.width);
    if (h > s.height) {
      c.fail("init.packing_fraction", fmt(eta),
             "the grains would fill the chute to h = " + fmt_derived(h) + " > domain.height = " + fmt(s.height) +
                 " (raise it, or the width, or lower grains.count)");
    }
    if (h < 2.0 * s.d_max()) {
      c.fail("init.packing_fraction", fmt(eta),
             "the grains would fill the chute only to h = " + fmt_derived(h) +
                 " < 2 d_max = " + fmt_derived(2.0 * s.d_max()) + " (lower it or raise grains.count)");
    }
  } else if (eta > 0.0) {
    const double cell = s.width * s.height;
    const double nominal = area / cell;
    if (std::abs(eta - nominal) > 0.5 * mean_area / cell) {
      const double need = std::round(eta * cell / mean_area);
      c.fail("init.packing_fraction", fmt(eta),
             std::string("in a ") + domain_name(s.domain) +
                 " domain the grains' own area sets the fraction: grains.count = " + std::to_string(s.grains) +
                 " fills " + fmt_derived(nominal) + " of width * height; " + fmt(eta) +
                 " needs grains.count = " + fmt_derived(need) + " (or leave init.packing_fraction out)");
    }
  }
}

// The whole file, or ok = false. A file that is not a regular file (a
// directory, /dev/zero, a pipe) or is larger than max_bytes is refused with
// `why` saying so (reading it could take forever or exhaust memory).
std::string read_file(const std::string& path, bool& ok, std::uintmax_t max_bytes, std::string& why) {
  ok = false;
  why.clear();
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status)) return {};
  if (!std::filesystem::is_regular_file(status)) {
    why = "not a regular file";
    return {};
  }
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (ec) return {};
  if (size > max_bytes) {
    why = std::to_string(size) + " bytes, more than the limit of " + std::to_string(max_bytes);
    return {};
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) return {};
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) return {};
  ok = true;
  return ss.str();
}

// TOML text to a table; a syntax error, or text that fails one of the
// parser's internal checks (toml_checked.hpp), is one line naming the file.
toml::table parse_toml(const std::string& text, const std::string& source) {
  try {
    return toml::parse(text, source);
  } catch (const toml::parse_error& err) {
    const auto& b = err.source().begin;
    throw SceneError(one_line(source + ":" + std::to_string(b.line) + ":" + std::to_string(b.column) +
                              ": toml syntax error: " + std::string(err.description())));
  } catch (const toml_checked::TomlCheckFailed& err) {
    throw SceneError(one_line(source + ": toml syntax error: not valid TOML (the parser's " + err.what() + ")"));
  }
}

}  // namespace

// ---------------------------------------------------------------------------
// the fields
// ---------------------------------------------------------------------------

std::span<const SceneField> scene_fields() {
  constexpr std::int64_t kInt = std::numeric_limits<int>::max();
  constexpr std::int64_t kI64 = std::numeric_limits<std::int64_t>::max();
  using S = Scene;
  // table, key, attribute, member, integer range, in the scene key, added with init.kind = "compress", doc
  static const SceneField fields[] = {
      {"scene", "name", "name", &S::name, 0, 0, false, false, "free text"},
      {"scene", "seed", "seed", &S::seed, 0, kI64, false, false, "random seed"},
      {"domain", "kind", "domain", &S::domain, 0, 0, true, false, "chute, periodic or box"},
      {"domain", "width", "width", &S::width, 0, 0, true, false, "[length] x extent (chute: walls at +-W/2)"},
      {"domain", "height", "height", &S::height, 0, 0, true, false, "[length] y extent (chute: ceiling height)"},
      {"domain", "gravity", "gravity", &S::gravity, 0, 0, true, false, "[length/time^2] body force per unit mass"},
      {"grains", "count", "grains", &S::grains, 1, kMaxGrains, true, false, "number of grains"},
      {"grains", "eps_d", "eps_d", &S::eps_d, 0, 0, true, false, "polydispersity: d = 2 + eps_d delta"},
      {"grains", "delta_cut", "delta_cut", &S::delta_cut, 0, 0, true, false,
       "delta redrawn until |delta| <= delta_cut"},
      {"grains", "mass", "mass", &S::mass, 0, 0, true, false, "[mass] every grain's mass"},
      {"collisions", "mu", "mu", &S::mu, 0, 0, true, false, "normal restitution between grains"},
      {"collisions", "mu_wall", "mu_wall", &S::mu_wall, 0, 0, true, false, "tangential factor of the wall rule"},
      {"collisions", "collapse_model", "collapse_model", &S::collapse_model, 0, 0, true, false,
       "none, tc or threshold"},
      {"collisions", "tc", "tc", &S::tc, 0, 0, true, false, "[time] TC model duration"},
      {"collisions", "v_threshold", "v_threshold", &S::v_threshold, 0, 0, true, false,
       "[length/time] restitution threshold speed"},
      {"collisions", "impulse_rule", "impulse_rule", &S::impulse_rule, 0, 0, false, true,
       "unit_normal or unbiased: the impulse's rounding (docs/physics.md)"},
      {"collisions", "collapse_count", "collapse_count", &S::collapse_count, 2, kInt, false, false,
       "consecutive quick collisions that stop a run as collapsed"},
      {"collisions", "collapse_dt", "collapse_dt", &S::collapse_dt, 0, 0, false, false,
       "[time] what counts as quick for collapse_count"},
      {"sieve", "enabled", "sieve", &S::sieve, 0, 0, true, false, "false: the floor is a plain wall"},
      {"sieve", "p", "p", &S::p, 0, 0, true, false, "probability that a grain hitting the floor is reflected"},
      {"injection", "height", "inject_height", &S::inject_height, 0, 0, true, false,
       "[length] bottom of the injection band"},
      {"injection", "velocity", "inject_velocity", &S::inject_velocity, 0, 0, true, false,
       "[length/time] velocity of an injected grain"},
      {"injection", "tries", "inject_tries", &S::inject_tries, 1, kInt, false, false, "placement draws per injection"},
      {"init", "kind", "init", &S::init, 0, 0, false, false, "lattice, random, file or compress"},
      {"init", "file", "init_file", &S::init_file, 0, 0, false, false, "initial state file (relative to the scene)"},
      {"init", "temperature", "init_temperature", &S::init_temperature, 0, 0, false, false,
       "[length^2/time^2] Gaussian velocities"},
      {"init", "spacing", "init_spacing", &S::init_spacing, 0, 0, false, false, "lattice spacing / largest diameter"},
      {"init", "fill_height", "init_fill_height", &S::init_fill_height, 0, 0, false, false,
       "[length] random init: region height (0: auto)"},
      {"init", "packing_fraction", "init_packing_fraction", &S::init_packing_fraction, 0, 0, false, true,
       "compress: target area fraction"},
      {"init", "start", "init_start", &S::init_start, 0, 0, false, true, "compress: random or lattice start"},
      {"init", "growth_rate", "init_growth_rate", &S::init_growth_rate, 0, 0, false, true,
       "compress: dD/dt of a mean grain"},
      {"init", "max_events", "init_max_events", &S::init_max_events, 1, kI64, false, true,
       "compress: events before the growth gives up"},
      {"engine", "sync_every", "sync_every", &S::sync_every, 1, kI64, false, false,
       "events between re-basing the clock"},
      {"rest", "enabled", "rest", &S::rest, 0, 0, false, true, "resting grains on (docs/physics.md)"},
      {"rest", "v_sleep", "rest_v_sleep", &S::rest_v_sleep, 0, 0, false, true, "[length/time] sleep below this speed"},
      {"rest", "t_sleep", "rest_t_sleep", &S::rest_t_sleep, 0, 0, false, true, "[time] ... for this long"},
      {"rest", "v_wake", "rest_v_wake", &S::rest_v_wake, 0, 0, false, true,
       "[length/time] an impact faster than this wakes a resting grain"},
      {"rest", "gap", "rest_gap", &S::rest_gap, 0, 0, false, true, "[length] a support within this gap holds a grain"},
      {"rest", "v_elastic", "rest_v_elastic", &S::rest_v_elastic, 0, 0, false, true,
       "[length/time] obstacle impacts slower than this are elastic"},
      {"rest", "v_min", "rest_v_min", &S::rest_v_min, 0, 0, false, true,
       "[length/time] least normal speed of an obstacle rebound"},
      {"", "", "source", &S::source, 0, 0, false, false, "the file the scene was read from (messages)"},
      {"", "", "text", &S::text, 0, 0, false, false, "the TOML text the scene was parsed from"},
  };
  return fields;
}

// ---------------------------------------------------------------------------
// public API
// ---------------------------------------------------------------------------

Scene load_scene(const std::string& path) {
  bool ok = false;
  std::string why;
  std::string text = read_file(path, ok, kMaxSceneBytes, why);
  if (!ok) throw SceneError(path + ": cannot open scene file" + (why.empty() ? "" : " (" + why + ")"));
  return parse_scene(text, path);
}

Scene parse_scene(const std::string& text, const std::string& source) {
  toml::table root = parse_toml(text, source);

  check_known(root, source);
  const Reader r(root, source);

  Scene s;
  s.source = source;
  s.text = text;

  for (const SceneField& f : scene_fields()) {
    if (f.table.empty()) continue;  // provenance: set above
    std::visit(
        [&](auto m) {
          using T = std::remove_reference_t<decltype(s.*m)>;
          if constexpr (std::is_enum_v<T>) {
            r.get_enum(f.table, f.key, s.*m);
          } else if constexpr (std::is_same_v<T, int> || std::is_same_v<T, std::uint64_t>) {
            if (auto v = r.integer(f.table, f.key, f.lo, f.hi)) s.*m = static_cast<T>(*v);
          } else {
            r.get(f.table, f.key, s.*m);
          }
        },
        f.member);
  }
  // Without a [sieve] table a non-chute domain simply has no sieve.
  if (!r.has_table("sieve") && s.domain != DomainKind::kChute) s.sieve = false;

  validate(s);
  return s;
}

Scene set_scene_keys(const Scene& scene, const std::vector<std::string>& assignments) {
  if (assignments.empty()) return scene;
  if (scene.text.empty()) throw SceneError(scene.source + ": the scene has no TOML text to set keys in");
  toml::table root = parse_toml(scene.text, scene.source);
  for (const std::string& a : assignments) {
    const std::size_t eq = a.find('=');
    const std::size_t dot = a.find('.');
    if (eq == std::string::npos || dot == std::string::npos || dot > eq || dot == 0 || dot + 1 == eq) {
      throw SceneError(scene.source + ": " + a + ": a scene key is set as TABLE.KEY=VALUE, e.g. collisions.mu=0.95");
    }
    const std::string table = a.substr(0, dot), key = a.substr(dot + 1, eq - dot - 1), value = a.substr(eq + 1);
    const TableSchema* ts = nullptr;
    for (const auto& t : schema())
      if (t.name == table) ts = &t;
    if (ts == nullptr) {
      throw SceneError(scene.source + ": " + a + ": unknown table " + table + " (known tables: " + join(table_names()) +
                       ")");
    }
    if (std::find(ts->keys.begin(), ts->keys.end(), key) == ts->keys.end()) {
      throw SceneError(scene.source + ": " + a + ": unknown key " + table + "." + key + " (known: " + join(ts->keys) +
                       ")");
    }
    // VALUE is a TOML value (0.95, 4200, [0.0, -5.0], "tc", true); a bare word
    // that is not one is taken as a string, so collapse_model=tc needs no quotes.
    toml::table parsed;
    try {
      parsed = toml::parse("v = " + value);
    } catch (const toml::parse_error&) {
      parsed = toml::table{{"v", value}};
    } catch (const toml_checked::TomlCheckFailed&) {
      parsed = toml::table{{"v", value}};
    }
    if (!root.contains(table)) root.insert(table, toml::table{});
    toml::table* t = root.get_as<toml::table>(table);
    if (t == nullptr) throw SceneError(scene.source + ": " + table + ": is not a table");
    t->insert_or_assign(key, *parsed.get("v"));
  }
  std::ostringstream text;
  text << root << '\n';
  try {
    Scene out = parse_scene(text.str(), scene.source);
    return out;
  } catch (const SceneError& e) {
    std::string all;
    for (const std::string& a : assignments) all += (all.empty() ? "" : " ") + a;
    throw SceneError(std::string(e.what()) + " (set on the command line: " + all + ")");
  }
}

void validate(const Scene& s) {
  const Checker c(s.source);

  // domain
  c.gt("domain.width", s.width, 0.0);
  c.gt("domain.height", s.height, 0.0);
  c.finite("domain.gravity", s.gravity);

  // grains
  c.ge("grains.count", std::int64_t{s.grains}, 1);
  c.le("grains.count", std::int64_t{s.grains}, kMaxGrains);
  c.ge("grains.eps_d", s.eps_d, 0.0);
  c.gt("grains.delta_cut", s.delta_cut, 0.0);
  if (s.d_min() < kMinDiameter - 1e-12) {
    c.fail("grains.eps_d", fmt(s.eps_d),
           "no diameter may be below 0.2: need eps_d * delta_cut <= 1.8 (grains.delta_cut = " + fmt(s.delta_cut) +
               ", eps_d * delta_cut = " + fmt_derived(s.eps_d * s.delta_cut) + ")");
  }
  c.gt("grains.mass", s.mass, 0.0);

  // collisions
  c.in("collisions.mu", s.mu, 0.0, 1.0, true);
  c.in("collisions.mu_wall", s.mu_wall, 0.0, 1.0, false);
  c.ge("collisions.tc", s.tc, 0.0);
  c.ge("collisions.v_threshold", s.v_threshold, 0.0);
  c.ge("collisions.collapse_count", std::int64_t{s.collapse_count}, 2);
  c.gt("collisions.collapse_dt", s.collapse_dt, 0.0);

  // sieve
  c.in("sieve.p", s.p, 0.0, 1.0, false);
  if (s.sieve && s.domain != DomainKind::kChute) {
    c.fail("sieve.enabled", "true",
           std::string("only a chute has a sieve floor (domain.kind = \"") + domain_name(s.domain) +
               "\"): set sieve.enabled = false or leave out [sieve]");
  }

  // injection
  c.finite("injection.height", s.inject_height);
  c.finite("injection.velocity", s.inject_velocity);
  c.ge("injection.tries", std::int64_t{s.inject_tries}, 1);

  // init
  c.ge("init.spacing", s.init_spacing, 1.0);
  c.ge("init.temperature", s.init_temperature, 0.0);
  c.ge("init.fill_height", s.init_fill_height, 0.0);
  if (s.init_fill_height > s.height) {
    c.fail("init.fill_height", fmt(s.init_fill_height), "must be <= domain.height = " + fmt(s.height));
  }
  if (s.init == InitKind::kFile && s.init_file.empty()) {
    c.fail("init.file", quote(s.init_file),
           std::string("must be given when init.kind = \"") + init_name(s.init) + "\"");
  }

  if (s.init == InitKind::kCompress) validate_compress(s, c);

  // rest
  c.gt("rest.v_sleep", s.rest_v_sleep, 0.0);
  c.ge("rest.t_sleep", s.rest_t_sleep, 0.0);
  c.gt("rest.gap", s.rest_gap, 0.0);
  if (s.rest_gap > 0.1) c.fail("rest.gap", fmt(s.rest_gap), "must be <= 0.1 (a contact tolerance, in radii)");
  if (s.rest_v_wake < s.rest_v_sleep) {
    c.fail("rest.v_wake", fmt(s.rest_v_wake), "must be >= rest.v_sleep = " + fmt(s.rest_v_sleep));
  }
  c.ge("rest.v_elastic", s.rest_v_elastic, 0.0);
  c.gt("rest.v_min", s.rest_v_min, 0.0);
  if (s.rest_v_min > s.rest_v_sleep) {
    c.fail("rest.v_min", fmt(s.rest_v_min), "must be <= rest.v_sleep = " + fmt(s.rest_v_sleep));
  }
  if (s.rest && !s.has_gravity()) {
    c.fail("rest.enabled", "true", "grains can rest only under gravity (domain.gravity = [0, 0])");
  }

  // engine
  if (s.sync_every < 1) c.fail("engine.sync_every", std::to_string(s.sync_every), "must be >= 1");

  // geometry (needs the grain sizes, checked above)
  const double dmax = s.d_max();
  if (s.domain == DomainKind::kPeriodic) {
    // minimum-image convention: a cell of side >= d_max, at least 3 per direction
    if (s.width < 3.0 * dmax)
      c.fail("domain.width", fmt(s.width),
             "must be >= 3 * d_max = " + fmt_derived(3.0 * dmax) + " for a periodic domain");
    if (s.height < 3.0 * dmax)
      c.fail("domain.height", fmt(s.height),
             "must be >= 3 * d_max = " + fmt_derived(3.0 * dmax) + " for a periodic domain");
  } else {
    const std::string kind = domain_name(s.domain);
    if (s.width < 2.0 * dmax)
      c.fail("domain.width", fmt(s.width),
             "must be >= 2 * d_max = " + fmt_derived(2.0 * dmax) + " for a " + kind + " domain");
    if (s.height < 2.0 * dmax)
      c.fail("domain.height", fmt(s.height),
             "must be >= 2 * d_max = " + fmt_derived(2.0 * dmax) + " for a " + kind + " domain");
  }
  if (s.has_injection()) {
    const double lo = dmax / 2.0;
    const double hi = s.height - dmax / 2.0;
    if (!(s.inject_height >= lo && s.inject_height <= hi)) {
      c.fail("injection.height", fmt(s.inject_height),
             "must be in [" + fmt_derived(lo) + ", " + fmt_derived(hi) +
                 "] (d_max / 2 above the floor, d_max / 2 below domain.height)");
    }
  }

  // magnitudes the engine can hold (the constants above)
  if (s.delta_cut < kMinDeltaCut) {
    c.fail("grains.delta_cut", fmt(s.delta_cut),
           "must be >= " + fmt(kMinDeltaCut) +
               ": the diameter redraw loop (until |delta| <= delta_cut) would accept "
               "fewer than 1 in 1000 normal draws");
  }
  const double cells = std::floor(s.width / dmax) * std::floor(s.height / dmax);
  if (!(cells <= kMaxCells)) {
    const bool tall = s.height >= s.width;
    c.fail(tall ? "domain.height" : "domain.width", fmt(tall ? s.height : s.width),
           "the engine's cell grid (width / d_max x height / d_max = " + fmt_derived(cells) +
               " cells) must have at most 2e9 cells (the engine's cell index)");
  }
  if (const double g2 = 2.0 * std::hypot(s.gravity.x, s.gravity.y) * s.height; !(g2 <= kMaxSpeed2)) {
    c.fail("domain.gravity", fmt(s.gravity),
           "the free-fall speed squared over the domain, 2 |g| height = " + fmt_derived(g2) +
               ", must be <= 1e100 (sums of squared energies would overflow)");
  }
  if (!(2.0 * s.init_temperature <= kMaxSpeed2)) {
    c.fail("init.temperature", fmt(s.init_temperature),
           "the initial speed squared, 2 * temperature, must be <= 1e100 (sums of squared energies would overflow)");
  }
  if (const double v2 = s.inject_velocity.x * s.inject_velocity.x + s.inject_velocity.y * s.inject_velocity.y;
      !(v2 <= kMaxSpeed2)) {
    c.fail("injection.velocity", fmt(s.inject_velocity),
           "|velocity|^2 = " + fmt_derived(v2) + " must be <= 1e100 (sums of squared energies would overflow)");
  }

  // the domain must be able to hold the grains at all
  const double grain_area = std::numbers::pi * (1.0 + s.eps_d * s.eps_d / 4.0) * s.grains;
  const double capacity = kMaxPacking * s.width * s.height;
  if (!(grain_area < capacity)) {
    c.fail("grains.count", std::to_string(s.grains),
           "the domain cannot hold them: mean grain area pi * (1 + eps_d^2/4) * count = " + fmt_derived(grain_area) +
               " must be < 0.9069 * width * height = " + fmt_derived(capacity));
  }
}

std::vector<GrainState> load_initial_state(const Scene& scene) {
  if (scene.init_file.empty()) {
    fail(scene.source, "init.file", quote(scene.init_file), "must be given when init.kind = \"file\"");
  }
  std::filesystem::path path(scene.init_file);
  if (path.is_relative() && scene.source != "<memory>") {
    path = std::filesystem::path(scene.source).parent_path() / path;
  }
  const std::string file = path.string();

  bool ok = false;
  std::string why;
  const std::uintmax_t limit = kInitFileBytesPerGrain * static_cast<std::uintmax_t>(scene.grains) + kInitFileSlack;
  const std::string text = read_file(file, ok, limit, why);
  if (!ok) {
    throw SceneError(file + ": cannot open initial state file (init.file in " + scene.source + ")" +
                     (why.empty() ? ""
                                  : ": " + why +
                                        (why.rfind("not", 0) == 0 ? ""
                                                                  : " (" + std::to_string(kInitFileBytesPerGrain) +
                                                                        " bytes per grain of grains.count + 1 MiB)")));
  }

  static constexpr std::string_view kFields[5] = {"x", "y", "vx", "vy", "diameter"};
  std::vector<GrainState> grains;
  std::size_t line_no = 0;
  std::size_t pos = 0;
  while (pos <= text.size()) {
    std::size_t end = text.find('\n', pos);
    if (end == std::string::npos) end = text.size();
    std::string_view line(text.data() + pos, end - pos);
    pos = end + 1;
    ++line_no;
    if (auto hash = line.find('#'); hash != std::string_view::npos) line = line.substr(0, hash);

    std::vector<std::string_view> tokens;
    std::size_t i = 0;
    while (i < line.size()) {
      while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
      std::size_t j = i;
      while (j < line.size() && !std::isspace(static_cast<unsigned char>(line[j]))) ++j;
      if (j > i) tokens.push_back(line.substr(i, j - i));
      i = j;
    }
    if (tokens.empty()) continue;

    const std::string where = file + ":" + std::to_string(line_no) + ": ";
    if (tokens.size() != 5) {
      throw SceneError(where + "expected 5 numbers \"x y vx vy diameter\", got " + std::to_string(tokens.size()));
    }
    double v[5];
    for (int k = 0; k < 5; ++k) {
      std::string_view t = tokens[k];
      std::string_view num = (t.size() > 1 && t[0] == '+') ? t.substr(1) : t;
      auto res = std::from_chars(num.data(), num.data() + num.size(), v[k]);
      if (res.ec != std::errc() || res.ptr != num.data() + num.size()) {
        throw SceneError(one_line(where + std::string(kFields[k]) + " = " + std::string(t) + ": not a number"));
      }
      if (!std::isfinite(v[k])) {
        throw SceneError(where + std::string(kFields[k]) + " = " + fmt(v[k]) + ": must be finite");
      }
    }
    if (!(v[4] > 0.0)) throw SceneError(where + "diameter = " + fmt(v[4]) + ": must be > 0");
    if (grains.size() == static_cast<std::size_t>(scene.grains)) {
      throw SceneError(where + "more grains than grains.count = " + std::to_string(scene.grains) + " (" + scene.source +
                       ")");
    }
    grains.push_back(GrainState{Vec2{v[0], v[1]}, Vec2{v[2], v[3]}, v[4]});
  }

  if (grains.size() != static_cast<std::size_t>(scene.grains)) {
    throw SceneError(file + ": " + std::to_string(grains.size()) +
                     " grains, but grains.count = " + std::to_string(scene.grains) + " (" + scene.source + ")");
  }
  return grains;
}

}  // namespace granular
