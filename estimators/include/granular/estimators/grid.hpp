// granular estimators — the spatial grid, the time windows and the common
// configuration every estimator takes.
//
// The grid is a rectangle [x0, x1] x [y0, y1] (default: the whole domain)
// divided into nx x ny equal cells. Cell (ix, iy) has flat index iy * nx + ix.
// Two families of faces carry fluxes:
//   x-faces: the vertical line x = x0 + L hx (L = 0 .. nx) within row iy,
//            flat index iy * (nx + 1) + L;
//   y-faces: the horizontal line y = y0 + L hy (L = 0 .. ny) within column ix,
//            flat index L * nx + ix.
// In a periodic domain the grid must be the whole box; face L = nx is then the
// same line as face 0 and only face 0 is used (column nx stays zero).
//
// Time is cut into windows of equal duration `window`: window k holds the
// events with t0 + k window <= t < t0 + (k + 1) window (t0 = 0 by default:
// absolute simulated time), so runs that continue one another, or replicas of
// one scene, share window indices and merge window by window.
#pragma once

#include <cmath>
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "granular/scene.hpp"

namespace granular::estimators {

// Configuration as text key/value pairs, as given on a command line
// (`--set cells=25,150`) or stored in a results file. Keys "name.key" apply to
// the estimator `name` only; plain keys apply to every estimator.
using Options = std::map<std::string, std::string>;

// A bad configuration value; what() names the estimator, the key, the value
// and the constraint: "stress: window = -1: must be a positive number (time)".
class ConfigError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

struct Grid {
  double x0 = 0.0, x1 = 1.0, y0 = 0.0, y1 = 1.0;  // [length] the region
  int nx = 1, ny = 1;                             // cells along x and y
  bool periodic_x = false, periodic_y = false;    // the region is a periodic box

  double hx() const { return (x1 - x0) / nx; }  // [length]
  double hy() const { return (y1 - y0) / ny; }
  double cell_area() const { return hx() * hy(); }  // [length^2]
  int cells() const { return nx * ny; }
  int xfaces() const { return (nx + 1) * ny; }
  int yfaces() const { return nx * (ny + 1); }
  int cell(int ix, int iy) const { return iy * nx + ix; }
  int xface(int line, int iy) const { return iy * (nx + 1) + line; }
  int yface(int ix, int line) const { return line * nx + ix; }
  double x_line(int line) const { return x0 + line * hx(); }  // position of x-line `line`
  double y_line(int line) const { return y0 + line * hy(); }
  double x_centre(int ix) const { return x0 + (ix + 0.5) * hx(); }
  double y_centre(int iy) const { return y0 + (iy + 0.5) * hy(); }
  bool operator==(const Grid&) const = default;
};

struct CommonConfig {
  // Left as it is (region NaN, cells 0), the grid takes the scene's defaults
  // when the config is settled (OptionKeys::settle): the whole domain, cells
  // of about 2 x 4 (the `region` and `cells` keys below).
  Grid grid{std::nan(""), std::nan(""), std::nan(""), std::nan(""), 0, 0};
  double window = 10.0;  // [time] duration of one time window (block analysis unit)
  double t0 = 0.0;       // [time] origin of window 0
  // Heights [length] at which 1-D profiles across x are reported (the paper's
  // y = 100). A slice averages the rows whose cells overlap
  // [y - slice_width/2, y + slice_width/2]; slice_width = 0 takes the one row
  // containing y.
  std::vector<double> slices;
  double slice_width = 0.0;  // [length]
  bool operator==(const CommonConfig&) const = default;
};

// An option's type: how its text is parsed and refused, and the HDF5 type a
// results file stores it with (integers int64, floats IEEE double, booleans
// an enum of int8, strings variable-length UTF-8, lists 1-D arrays; an empty
// list is stored as the empty string).
enum class OptionType { kBool, kInteger, kFloat, kString, kIntegerList, kFloatList };

// An estimator's options as text, with each key's declared type.
struct OptionList {
  Options values;
  std::map<std::string, OptionType> types;
};

// Reads the common keys from `options` (removing them):
//   region = "x0,x1,y0,y1"  (default: the domain: [-W/2, W/2] x [0, H])
//   cells  = "nx,ny"        (default: cells of about 2 x 4: one mean diameter across,
//                            two along y)
//   window = T              (default 10)
//   t0     = T              (default 0)
//   slices = "y1,y2,..."    (default: none)
//   slice_width = w         (default 0)
// Throws ConfigError naming `estimator`, the key, the value and the rule.
CommonConfig parse_common(std::string_view estimator, const Scene& scene, Options& options);

// The keys and values that reproduce `config` exactly (%.17g numbers).
Options to_options(const CommonConfig& config);

// The options that apply to `estimator`: the plain keys, and "estimator.key"
// with the prefix removed; keys with another estimator's prefix are dropped.
Options options_for(std::string_view estimator, const Options& all);

// Throws ConfigError if `options` still holds a key; the message lists the
// common keys (parse_common) and then `own`.
void refuse_unknown(std::string_view estimator, const Options& options, const std::vector<std::string>& own = {});

// For estimators with no keys of their own: parse_common on a copy of
// `options`, refusing anything else.
CommonConfig parse_common_only(std::string_view estimator, const Scene& scene, const Options& options);

// Throws ConfigError "estimator: key = value: rule" (the message convention).
[[noreturn]] void refuse_option(std::string_view estimator, const std::string& key, const std::string& value,
                                const std::string& rule);

// Throws ConfigError if `options` still holds a key; the message lists `known`.
void refuse_unknown_keys(std::string_view estimator, const Options& options, const std::vector<std::string>& known);

// Parsing helpers with the ConfigError message convention, one per type.
double parse_number(std::string_view estimator, const std::string& key, const std::string& value);
// An integer (written as digits, or as a number with an integral value such
// as 1e3); "must be an integer" otherwise.
std::int64_t parse_integer(std::string_view estimator, const std::string& key, const std::string& value);
// "true" or "false" (also 1 and 0); "must be true or false" otherwise.
bool parse_bool(std::string_view estimator, const std::string& key, const std::string& value);
std::vector<double> parse_numbers(std::string_view estimator, const std::string& key, const std::string& value);
std::string format_number(double v);  // %.17g

// Reads `key` = "x,y" (removing it from `options`) into x, y (left unchanged
// when the key is absent: the caller's default). The point, given or
// default, must lie inside the scene's domain [-W/2, W/2] x [0, height];
// otherwise ConfigError "estimator: key = x,y: must lie inside the domain ...".
void parse_point(std::string_view estimator, const Scene& scene, Options& options, const std::string& key, double& x,
                 double& y);

// "" if (x, y) lies inside the scene's domain [-W/2, W/2] x [0, height],
// else the rule "must lie inside the domain [..]".
std::string domain_rule(const Scene& scene, double x, double y);

// Window index of time t: floor((t - t0) / window).
inline std::int64_t window_of(double t, double t0, double window) {
  return static_cast<std::int64_t>(std::floor((t - t0) / window));
}

// A key of the scene's physics, for merge checks: every field that changes the
// dynamics except the seed, the initial state and the provenance (so replicas
// with different seeds merge, different scenes do not).
std::string scene_key(const Scene& scene);

}  // namespace granular::estimators
