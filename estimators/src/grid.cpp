// Common configuration: parsing and validation with messages that name the
// estimator, the key, the value and the constraint.
#include "granular/estimators/grid.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <type_traits>
#include <variant>

#include "granular/estimators/option_keys.hpp"
#include "granular/scene_fields.hpp"

namespace granular::estimators {
[[noreturn]] void refuse_option(std::string_view estimator, const std::string& key, const std::string& value,
                                const std::string& rule) {
  throw ConfigError(std::string(estimator) + ": " + key + " = " + value + ": " + rule);
}

std::string format_number(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

double parse_number(std::string_view estimator, const std::string& key, const std::string& value) {
  std::size_t used = 0;
  double v = 0.0;
  try {
    v = std::stod(value, &used);
  } catch (const std::exception&) {
    refuse_option(estimator, key, value, "must be a number");
  }
  if (used != value.size() || !std::isfinite(v)) refuse_option(estimator, key, value, "must be a finite number");
  return v;
}

std::vector<double> parse_numbers(std::string_view estimator, const std::string& key, const std::string& value) {
  std::vector<double> out;
  // 'x' separates "25x150" but is not a separator inside numbers like "1e3".
  std::string cleaned = value;
  for (char& c : cleaned) {
    if (c == 'x' || c == 'X') c = ',';
  }
  std::string cur;
  for (char c : cleaned + ",") {
    if (c == ',' || c == ' ' || c == ';' || c == '[' || c == ']') {
      if (!cur.empty()) out.push_back(parse_number(estimator, key, cur));
      cur.clear();
    } else {
      cur += c;
    }
  }
  return out;
}

std::int64_t parse_integer(std::string_view estimator, const std::string& key, const std::string& value) {
  std::size_t used = 0;
  double v = 0.0;
  try {
    v = std::stod(value, &used);
  } catch (const std::exception&) {
    refuse_option(estimator, key, value, "must be an integer");
  }
  if (used != value.size() || !std::isfinite(v) || v != std::floor(v) || std::abs(v) > 9e15) {
    refuse_option(estimator, key, value, "must be an integer");
  }
  return static_cast<std::int64_t>(v);
}

bool parse_bool(std::string_view estimator, const std::string& key, const std::string& value) {
  if (value == "true" || value == "1") return true;
  if (value == "false" || value == "0") return false;
  refuse_option(estimator, key, value, "must be true or false");
}

std::string domain_rule(const Scene& scene, double x, double y) {
  const double half = 0.5 * scene.width;
  if (x >= -half && x <= half && y >= 0.0 && y <= scene.height) return "";
  return "must lie inside the domain [" + format_number(-half) + ", " + format_number(half) + "] x [0, " +
         format_number(scene.height) + "]";
}

void parse_point(std::string_view estimator, const Scene& scene, Options& options, const std::string& key, double& x,
                 double& y) {
  if (auto it = options.find(key); it != options.end()) {
    const std::vector<double> v = parse_numbers(estimator, key, it->second);
    if (v.size() != 2) refuse_option(estimator, key, it->second, "must be two numbers x0,y0 (length)");
    x = v[0];
    y = v[1];
    options.erase(it);
  }
  const std::string rule = domain_rule(scene, x, y);
  if (!rule.empty()) refuse_option(estimator, key, format_number(x) + "," + format_number(y), rule);
}

namespace {

using Common = OptionKey<CommonConfig>;

std::string region_text(const CommonConfig& c) {
  return format_number(c.grid.x0) + "," + format_number(c.grid.x1) + "," + format_number(c.grid.y0) + "," +
         format_number(c.grid.y1);
}

void read_region(std::string_view estimator, const std::string& key, const std::string& text, CommonConfig& c) {
  const std::vector<double> r = parse_numbers(estimator, key, text);
  if (r.size() != 4) refuse_option(estimator, key, text, "must be four numbers x0,x1,y0,y1");
  c.grid.x0 = r[0];
  c.grid.x1 = r[1];
  c.grid.y0 = r[2];
  c.grid.y1 = r[3];
}

// The default region (the domain); x0 < x1, y0 < y1; a periodic domain's
// region is the whole box.
std::string settle_region(const Scene& scene, CommonConfig& c) {
  const double half = 0.5 * scene.width;
  Grid& g = c.grid;
  if (std::isnan(g.x0) && std::isnan(g.x1) && std::isnan(g.y0) && std::isnan(g.y1)) {
    g.x0 = -half;
    g.x1 = half;
    g.y0 = 0.0;
    g.y1 = scene.height;
  }
  if (!std::isfinite(g.x0) || !std::isfinite(g.x1) || !std::isfinite(g.y0) || !std::isfinite(g.y1)) {
    return "must be four finite numbers x0,x1,y0,y1";
  }
  if (!(g.x0 < g.x1) || !(g.y0 < g.y1)) return "must have x0 < x1 and y0 < y1";
  if (scene.domain == DomainKind::kPeriodic) {
    const double tol = 1e-9 * std::max(scene.width, scene.height);
    const bool whole = std::abs(g.x0 + half) <= tol && std::abs(g.x1 - half) <= tol && std::abs(g.y0) <= tol &&
                       std::abs(g.y1 - scene.height) <= tol;
    if (!whole) {
      return "in a periodic domain the region must be the whole box " + format_number(-half) + "," +
             format_number(half) + ",0," + format_number(scene.height);
    }
    g.x0 = -half;
    g.x1 = half;
    g.y0 = 0.0;
    g.y1 = scene.height;
    g.periodic_x = g.periodic_y = true;
  }
  return "";
}

void read_cells(std::string_view estimator, const std::string& key, const std::string& text, CommonConfig& c) {
  const std::vector<double> n = parse_numbers(estimator, key, text);
  if (n.size() != 2) refuse_option(estimator, key, text, "must be two counts nx,ny");
  for (double v : n) {
    if (!(v >= 1.0) || v != std::floor(v) || v > 1e6) {
      refuse_option(estimator, key, text, "counts must be integers >= 1 (and <= 1e6)");
    }
  }
  c.grid.nx = static_cast<int>(n[0]);
  c.grid.ny = static_cast<int>(n[1]);
}

// The default cells, then the size of the whole grid.
std::string settle_cells(const Scene&, CommonConfig& c) {
  const double w = c.grid.x1 - c.grid.x0, h = c.grid.y1 - c.grid.y0;
  // Default cells: one mean diameter (2) across, two (4) along y: the paper's
  // profiles are across x, vertical gradients in the chute are weak, and the
  // per-window sums (and the cost per event) halve against 2 x 2 cells.
  if (c.grid.nx == 0 && c.grid.ny == 0) {
    c.grid.nx = std::max(1, static_cast<int>(std::lround(w / 2.0)));
    c.grid.ny = std::max(1, static_cast<int>(std::lround(h / 4.0)));
  }
  if (c.grid.nx < 1 || c.grid.ny < 1 || c.grid.nx > 1000000 || c.grid.ny > 1000000) {
    return "counts must be integers >= 1 (and <= 1e6)";
  }
  if (static_cast<double>(c.grid.nx) * c.grid.ny > 5e7) return "more than 5e7 cells";
  return "";
}

std::string settle_slices(const Scene&, CommonConfig& c) {
  for (double y : c.slices) {
    if (!(y >= c.grid.y0 && y <= c.grid.y1)) {
      return "every height must lie in the region's y range [" + format_number(c.grid.y0) + ", " +
             format_number(c.grid.y1) + "]";
    }
  }
  return "";
}

bool finite(double v) { return std::isfinite(v); }

}  // namespace

const OptionKeys<CommonConfig>& common_keys() {
  static const OptionKeys<CommonConfig> keys({
      Common{"region", OptionType::kFloatList, read_region, settle_region, region_text},
      Common{"cells", OptionType::kIntegerList, read_cells, settle_cells,
             [](const CommonConfig& c) { return std::to_string(c.grid.nx) + "," + std::to_string(c.grid.ny); }},
      number_key<CommonConfig>("window", &CommonConfig::window, positive, "must be > 0 (simulated time units)"),
      number_key<CommonConfig>("t0", &CommonConfig::t0, finite, "must be a finite number (time)"),
      Common{"slices", OptionType::kFloatList,
             [](std::string_view estimator, const std::string& key, const std::string& text, CommonConfig& c) {
               c.slices = parse_numbers(estimator, key, text);
             },
             settle_slices,
             [](const CommonConfig& c) {
               std::string s;
               for (double y : c.slices) {
                 if (!s.empty()) s += ",";
                 s += format_number(y);
               }
               return s;
             }},
      number_key<CommonConfig>("slice_width", &CommonConfig::slice_width, non_negative, "must be >= 0 (length)"),
  });
  return keys;
}

CommonConfig parse_common(std::string_view estimator, const Scene& scene, Options& options) {
  CommonConfig c;
  common_keys().read(estimator, options, c);
  common_keys().settle(estimator, scene, c);
  return c;
}

Options to_options(const CommonConfig& c) { return common_keys().list(c).values; }

Options options_for(std::string_view estimator, const Options& all) {
  Options out;
  for (const auto& [key, value] : all) {
    const auto dot = key.find('.');
    if (dot == std::string::npos) {
      out.emplace(key, value);
    } else if (std::string_view(key).substr(0, dot) == estimator) {
      out[key.substr(dot + 1)] = value;  // a prefixed key overrides the plain one
    }
  }
  return out;
}

void refuse_unknown_keys(std::string_view estimator, const Options& options, const std::vector<std::string>& known) {
  if (options.empty()) return;
  std::string list;
  for (const std::string& k : known) list += (list.empty() ? "" : ", ") + k;
  const auto& [key, value] = *options.begin();
  throw ConfigError(std::string(estimator) + ": " + key + " = " + value + ": unknown option (known: " + list + ")");
}

void refuse_unknown(std::string_view estimator, const Options& options, const std::vector<std::string>& own) {
  std::vector<std::string> known = common_keys().names();
  known.insert(known.end(), own.begin(), own.end());
  refuse_unknown_keys(estimator, options, known);
}

CommonConfig parse_common_only(std::string_view estimator, const Scene& scene, const Options& options) {
  return common_keys().parse(estimator, scene, options);
}

// "attr=value" for every field of scene_fields() marked in_key, in its order
// (enums and booleans as integers, a Vec2 as x,y, doubles to 17 digits).
std::string scene_key(const Scene& s) {
  std::ostringstream os;
  os.precision(17);
  for (const SceneField& f : scene_fields()) {
    if (!f.in_key) continue;
    if (os.tellp() > 0) os << ' ';
    os << f.attr << '=';
    std::visit(
        [&](auto m) {
          using T = std::remove_cvref_t<decltype(s.*m)>;
          if constexpr (std::is_same_v<T, Vec2>) {
            os << (s.*m).x << ',' << (s.*m).y;
          } else if constexpr (std::is_enum_v<T>) {
            os << static_cast<int>(s.*m);
          } else {
            os << s.*m;
          }
        },
        f.member);
  }
  return os.str();
}

}  // namespace granular::estimators
