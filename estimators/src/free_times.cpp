// free-times: options, construction and the per-event work (the estimator's
// definition and what it measures: free_times.hpp, docs/estimators.md "free-times").
#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "free_times.hpp"

namespace granular::estimators::free_times_detail {

// nb equal logarithmic bins spanning [lo, hi] exactly, nb = ceil(bpd log10(hi/lo)).
std::vector<double> log_edges(double lo, double hi, int bpd) {
  const double decades = std::log10(hi / lo);
  const int nb = std::max(1, static_cast<int>(std::ceil(bpd * decades - 1e-9)));
  std::vector<double> e(std::size_t(nb) + 1);
  for (int i = 0; i <= nb; ++i) e[std::size_t(i)] = lo * std::pow(hi / lo, double(i) / nb);
  e.front() = lo;
  e.back() = hi;
  return e;
}

Layout make_layout(int nb_tau, int nb_path, Offsets& off) {
  Layout l;
  off.tau = l.add("tau_hist", Site::kWindow, nb_tau, "", "completed free flights per log bin of the free time");
  off.path = l.add("path_hist", Site::kWindow, nb_path, "", "completed free flights per log bin of the arc length");
  off.chord = l.add("chord_hist", Site::kWindow, nb_path, "", "completed free flights per log bin of the chord");
  off.outside = l.add("out_of_range", Site::kWindow, 6, "",
                      "completed flights below / above the range: time, time, arc, arc, chord, chord");
  off.completed = l.add("completed", Site::kWindow, 1, "", "completed free flights (in the region)");
  off.tau_sum = l.add("tau_total", Site::kWindow, 1, "time", "sum of the free times of completed flights");
  off.path_sum = l.add("path_total", Site::kWindow, 1, "length", "sum of the arc lengths of completed flights");
  off.chord_sum = l.add("chord_total", Site::kWindow, 1, "length", "sum of the chords of completed flights");
  off.censored = l.add("censored_escapes", Site::kWindow, 1, "", "flights ended by an escape (right-censored)");
  return l;
}

// A range "lo,hi" with 0 < lo < hi.
OptionKey<Config> range_key(std::string key, double Config::*lo, double Config::*hi, std::string unit) {
  const std::string rule = "must be two numbers lo,hi with 0 < lo < hi (" + unit + ")";
  return {std::move(key), OptionType::kFloatList,
          [lo, hi, rule](std::string_view est, const std::string& k, const std::string& text, Config& c) {
            const std::vector<double> r = parse_numbers(est, k, text);
            if (r.size() != 2) refuse_option(est, k, text, rule);
            c.*lo = r[0];
            c.*hi = r[1];
          },
          [lo, hi, rule](const Scene&, Config& c) { return c.*lo > 0.0 && c.*hi > c.*lo ? std::string() : rule; },
          [lo, hi](const Config& c) { return format_number(c.*lo) + "," + format_number(c.*hi); }};
}

// The keys of Config, each declared once.
const OptionKeys<Config>& own_keys() {
  static const OptionKeys<Config> keys({
      range_key("tau_range", &Config::tau_lo, &Config::tau_hi, "time"),
      range_key("path_range", &Config::path_lo, &Config::path_hi, "length"),
      [] {  // after the ranges: the rule across keys, at most 1e5 bins over them
        OptionKey<Config> k = integer_key<Config>("bins_per_decade", &Config::bins_per_decade, 1, 10000,
                                                  "must be an integer in [1, 10000]");
        k.settle = [](const Scene&, Config& c) -> std::string {
          if (c.bins_per_decade < 1 || c.bins_per_decade > 10000) return "must be an integer in [1, 10000]";
          const double bins =
              c.bins_per_decade * std::max(std::log10(c.tau_hi / c.tau_lo), std::log10(c.path_hi / c.path_lo));
          return bins > 1e5 ? "more than 1e5 bins over tau_range / path_range" : "";
        };
        return k;
      }(),
      integer_key<Config>("raw_cap", &Config::raw_cap, 0, 1000000000,
                          "must be an integer in [0, 1e9] (0: keep no raw values)"),
      OptionKey<Config>{"attribute", OptionType::kString,
                        [](std::string_view est, const std::string& k, const std::string& text, Config& c) {
                          if (text == "start") {
                            c.attribute_end = false;
                          } else if (text == "end") {
                            c.attribute_end = true;
                          } else {
                            refuse_option(est, k, text, "must be start or end");
                          }
                        },
                        nullptr, [](const Config& c) { return std::string(c.attribute_end ? "end" : "start"); }},
  });
  return keys;
}

Config parse(const Scene& scene, const Options& options) {
  if (auto it = options.find("raw_stride"); it != options.end()) {
    refuse_option(kName, "raw_stride", it->second,
                  "no longer an option: the raw values are a uniform sample of the whole run's flights, at most "
                  "raw_cap of them (docs/estimators.md, free-times)");
  }
  return own_keys().parse(kName, scene, options);  // FreeTimesConfig's default cells: 1,1
}

FreeTimes::FreeTimes(const Scene& scene, const Config& c, int /*settled*/)
    : Estimator(kName, scene, c, layout_for(c), own_keys().list(c)),
      cfg_(c),
      g_(scene.gravity),
      tau_edges_(log_edges(cfg_.tau_lo, cfg_.tau_hi, cfg_.bins_per_decade)),
      path_edges_(log_edges(cfg_.path_lo, cfg_.path_hi, cfg_.bins_per_decade)),
      tau_axis_(tau_edges_),
      path_axis_(path_edges_) {
  make_layout(int(tau_edges_.size()) - 1, int(path_edges_.size()) - 1, off_);  // the offsets of layout_for's fields
}

Layout FreeTimes::layout_for(const Config& c) {
  Offsets off;
  return make_layout(int(log_edges(c.tau_lo, c.tau_hi, c.bins_per_decade).size()) - 1,
                     int(log_edges(c.path_lo, c.path_hi, c.bins_per_decade).size()) - 1, off);
}

}  // namespace granular::estimators::free_times_detail

namespace granular::estimators {

using free_times_detail::FreeTimes;
using free_times_detail::kName;
using free_times_detail::own_keys;

GRANULAR_REGISTER_ESTIMATOR(FreeTimes, "free-times",
                            "free times and free paths (arc, chord) between pair collisions: N(tau), densities, raw "
                            "values with censoring (paper's alpha)")

std::unique_ptr<Estimator> make_free_times(const Scene& scene, const FreeTimesConfig& config) {
  return std::make_unique<FreeTimes>(scene, config);
}

std::string validate(const Scene& scene, const FreeTimesConfig& config) {
  return rule_violation(own_keys(), kName, scene, config);
}

}  // namespace granular::estimators
