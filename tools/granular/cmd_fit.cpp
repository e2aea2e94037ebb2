// granular fit — power laws and the conductivity from a results file
// (docs/cli.md "granular fit", docs/fits.md).
//
//   granular fit results.h5 [--json fit.json] [--bootstrap N] [--gof N] [--seed S]
//                [--level L] [--xmin-range LO,HI] [--kappa-window LO,HI] [--slice Y] [--quick]
//
// Reads /estimators/free-times (raw per-flight values in state/, histograms in
// results/) and /estimators/energy/results (Q_c, dT/dx and rho nu across x at
// each slice) and runs the fits of granular::fit on them:
//   free time, free path: maximum likelihood on the raw values with
//       right-censoring, x_min by KS, bootstrap over grains (fit_power_law),
//       goodness of fit (power_law_gof), likelihood ratios against lognormal,
//       exponential and truncated power law (compare_power_law); without raw
//       values, the binned likelihood on the histogram (fit_power_law_binned);
//   free time, for comparison with the paper's figure: the Lomax survival
//       N(tau) = A (1 + tau/tau0)^-alpha_s by weighted least squares
//       (fit_survival_model); its density exponent alpha_s + 1 is the paper's alpha;
//   conductivity: Q_x = -kappa dT/dx with errors in both, and Q_x = -c rho f_c dT/dx
//       cell by cell (fit_conductivity).
// The convention: alpha is the DENSITY exponent (the paper's N(tau) is the
// unnormalised histogram of free times, N(tau) ~ tau^-alpha, alpha = 2.75 +- 0.05);
// alpha_survival = alpha - 1 is the exponent of the survival function P(T > tau).
// docs/fits.md "The exponent convention" gives the evidence.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "commands.hpp"
#include "progress.hpp"
#include "granular/io/results.hpp"
#include "granular/estimators/named_array.hpp"
#include "granular/fit/conductivity.hpp"
#include "granular/fit/powerlaw.hpp"
#include "granular/fit/survival_model.hpp"
#include "granular/version.hpp"

namespace granular::cli {

struct FitOptions {
  std::string file;               // FILE (results, HDF5)
  std::string json;               // --json FILE
  std::string bootstrap = "200";  // --bootstrap N (0 or >= 2)
  std::string gof = "100";        // --gof N (0 = skip, else >= 2)
  std::uint64_t seed = 1999;      // --seed S
  double level = 0.9;             // --level L
  std::string xmin_range;         // --xmin-range LO,HI (free time)
  std::string path_xmin_range;    // --path-xmin-range LO,HI (free path)
  std::string kappa_window;       // --kappa-window LO,HI (x across the chute)
  double slice = 0.0;             // --slice Y (used when given)
  bool quick = false;             // --quick
  unsigned threads = 0;           // --threads N (0 = all cores)
  CLI::App* command = nullptr;
};

namespace {

namespace fs = std::filesystem;
namespace gf = granular::fit;
namespace ge = granular::estimators;
using nlohmann::json;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

const char* const kConvention =
    "alpha is the density exponent: p(tau) ~ tau^-alpha, the paper's N(tau) (an unnormalised histogram of free "
    "times; alpha = 2.75 +- 0.05); alpha_survival = alpha - 1 is the exponent of the survival function "
    "P(T > tau) ~ tau^-(alpha-1)";

// --- small helpers ---------------------------------------------------------------

json num(double v) { return std::isfinite(v) ? json(v) : json(nullptr); }

json estimate_json(const gf::Estimate& e) {
  return {{"value", num(e.value)},
          {"sigma", num(e.sigma)},
          {"low", num(e.low)},
          {"high", num(e.high)},
          {"level", num(e.level)},
          {"sigma_method", e.sigma_method},
          {"interval_method", e.interval_method}};
}

// "1.7493 ± 0.0175" or "-" (NaN).
std::string pm(double v, double s, int prec = 4) {
  if (!std::isfinite(v)) return "-";
  if (!std::isfinite(s)) return format("%.*g", prec + 1, v);
  return format("%.*g ± %.2g", prec + 1, v, s);
}
std::string interval(double lo, double hi, int prec = 4) {
  if (!std::isfinite(lo) || !std::isfinite(hi)) return "-";
  return format("[%.*g, %.*g]", prec, lo, prec, hi);
}
std::string g6(double v) { return std::isfinite(v) ? format("%.6g", v) : (std::isinf(v) ? "inf" : "-"); }

// "LO,HI" (either may be inf) -> {lo, hi}; UsageError naming the option.
std::pair<double, double> parse_range(const std::string& text, const std::string& option) {
  const auto comma = text.find(',');
  auto bad = [&](const std::string& why) { return UsageError(option + " " + text + ": " + why); };
  if (comma == std::string::npos) throw bad("must be LO,HI (two numbers, e.g. 0.5,20)");
  auto one = [&](const std::string& s) {
    std::size_t used = 0;
    double v = kNaN;
    try {
      v = std::stod(s, &used);
    } catch (const std::exception&) {
      throw bad("must be LO,HI (two numbers, e.g. 0.5,20), not " + s);
    }
    if (used != s.size() || std::isnan(v)) throw bad("must be LO,HI (two numbers, e.g. 0.5,20), not " + s);
    return v;
  };
  const double lo = one(text.substr(0, comma)), hi = one(text.substr(comma + 1));
  if (!(lo < hi)) throw bad("need LO < HI");
  return {lo, hi};
}

std::size_t replicates_option(const std::string& text, const std::string& option) {
  const std::uint64_t n = parse_count(text, option);
  if (n == 1) throw UsageError(option + " 1: use 0 (none) or at least 2 replicates");
  return static_cast<std::size_t>(n);
}

// --- the results file -------------------------------------------------------------

struct FileContents {
  bool free_times = false, energy = false;
};

// Checks that `path` is a granular results file of a version this build reads
// and says which estimators it holds; throws UsageError naming the file otherwise.
FileContents inspect(const std::string& path) {
  io::ResultsSummary summary;
  try {
    summary = io::probe_results(path);
    // Every file the tools write has a /scene: its estimators are rebuilt and
    // their stored state checked against their own layout before any fit.
    if (io::has_group(path, "/scene")) (void)io::read_results(path);
  } catch (const io::ResultsFileError& e) {
    throw UsageError(std::string(e.what()) +
                     " (granular fit reads the results files of granular run --out, "
                     "granular estimate or granular merge)");
  }
  FileContents c;
  for (const std::string& name : summary.estimators) {
    if (name == "free-times") c.free_times = true;
    if (name == "energy") c.energy = io::has_group(path, "/estimators/energy/results");
  }
  return c;
}

bool group_exists(const std::string& path, const std::string& group) { return io::has_group(path, group); }

const ge::NamedArray* find(const std::vector<ge::NamedArray>& arrays, const std::string& name) {
  return ge::find_array_or_null(arrays, name);
}

// A float array (int64 converted).
std::vector<double> values_of(const ge::NamedArray& a) {
  if (!a.integer) return a.f64;
  return std::vector<double>(a.i64.begin(), a.i64.end());
}

// --- the power-law tails -------------------------------------------------------------

struct TailData {
  std::string key;     // "free_time", "free_path" (JSON)
  std::string label;   // "free time"
  std::string symbol;  // "tau", "l"
  std::string unit;    // of the values
  std::string prefix;  // top-level JSON prefix: "alpha", "path_alpha"
  std::string source;  // "raw" or "binned"
  std::string note;    // why binned / what was dropped
  // raw
  std::vector<double> values;
  std::vector<std::uint8_t> censored;
  std::vector<std::uint64_t> groups;
  std::size_t dropped_invalid = 0;  // non-finite or <= 0 values left out
  // binned
  std::vector<double> edges, counts;
  bool available = false;
  std::string missing;  // when !available: what is missing
};

struct TailFit {
  const TailData* data = nullptr;
  bool done = false;
  gf::PowerLawFit ml;
  gf::BinnedPowerLawFit binned;
  bool gof_done = false;
  gf::GofResult gof;
  bool cmp_done = false;
  gf::PowerLawComparison cmp;
  std::string gof_note, cmp_note;
  double seconds = 0.0;  // wall seconds: all of this fit
  double seconds_fit = 0.0, seconds_gof = 0.0, seconds_compare = 0.0;
  // unified view
  // alpha() is the density exponent (the paper's alpha); alpha_survival() = alpha() - 1.
  const gf::Estimate& alpha() const { return data->source == "raw" ? ml.alpha_density : binned.alpha_density; }
  const gf::Estimate& alpha_survival() const {
    return data->source == "raw" ? ml.alpha_survival : binned.alpha_survival;
  }
  const gf::Estimate& x_min() const { return data->source == "raw" ? ml.x_min : binned.x_min; }
  bool converged() const { return data->source == "raw" ? ml.converged : binned.converged; }
  const std::string& message() const { return data->source == "raw" ? ml.message : binned.message; }
  std::string method() const {
    if (data->source == "raw") {
      std::string m = "maximum likelihood on raw values (continuous power law above x_min";
      m += data->censored.empty() ? "" : ", right-censoring";
      m += "), x_min by Kolmogorov-Smirnov";
      return m;
    }
    return "binned multinomial likelihood on the histogram (Virkar & Clauset 2014), x_min = the edge by KS; "
           "no censoring, no groups";
  }
};

// Raw values of `name` from the free-times state, with censoring and grains.
// A stored array the fits read as a list of values: one-dimensional, of the
// type the estimator writes (forged or damaged files are refused, naming it).
void require_vector(const ge::NamedArray& a, bool integer, const std::string& where) {
  if (a.integer != integer) {
    throw UsageError(where + a.name + ": stored as " + (a.integer ? "integers" : "floating-point values") +
                     ", expected " + (integer ? "integers" : "floating-point values"));
  }
  if (a.shape.size() != 1) {
    throw UsageError(where + a.name + ": has " + std::to_string(a.shape.size()) + " dimensions, expected 1");
  }
}

void load_raw(TailData& d, const std::vector<ge::NamedArray>& state, const std::string& name, const std::string& file) {
  const ge::NamedArray* v = find(state, name);
  if (v == nullptr || v->size() == 0) return;
  const std::size_t n = v->size();
  const std::string where = file + ": /estimators/free-times/state/";
  require_vector(*v, false, where);
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(v->f64[i]))
      throw UsageError(where + name + "[" + std::to_string(i) +
                       "] = " + (std::isnan(v->f64[i]) ? std::string("nan") : g6(v->f64[i])) + ": not finite");
  }
  const ge::NamedArray* c = find(state, "raw_censored");
  const ge::NamedArray* g = find(state, "raw_grain");
  if (c != nullptr && c->size() != n)
    throw UsageError(where + "raw_censored has " + std::to_string(c->size()) + " values, " + name + " " +
                     std::to_string(n));
  if (g != nullptr && g->size() != n)
    throw UsageError(where + "raw_grain has " + std::to_string(g->size()) + " values, " + name + " " +
                     std::to_string(n));
  if (g != nullptr) {
    require_vector(*g, true, where);
    for (std::size_t i = 0; i < n; ++i) {  // flight indices of one run: far below 2^53
      if (g->i64[i] < 0 || g->i64[i] >= (std::int64_t{1} << 53)) {
        throw UsageError(where + "raw_grain[" + std::to_string(i) + "] = " + std::to_string(g->i64[i]) +
                         ": out of range (0 <= raw_grain < 2^53)");
      }
    }
  }
  const std::vector<double> x = values_of(*v);
  d.values.reserve(n);
  if (c != nullptr) d.censored.reserve(n);
  if (g != nullptr) d.groups.reserve(n);
  for (std::size_t i = 0; i < n; ++i) {
    std::uint8_t cens = 0;
    if (c != nullptr) {
      const double ci = c->integer ? static_cast<double>(c->i64[i]) : c->f64[i];
      if (ci != 0.0 && ci != 1.0)
        throw UsageError(where + "raw_censored[" + std::to_string(i) + "] = " + g6(ci) + ": must be 0 or 1");
      cens = ci != 0.0 ? 1 : 0;
    }
    if (!(std::isfinite(x[i]) && x[i] > 0.0)) {
      ++d.dropped_invalid;
      continue;
    }
    d.values.push_back(x[i]);
    if (c != nullptr) d.censored.push_back(cens);
    if (g != nullptr)
      d.groups.push_back(static_cast<std::uint64_t>(g->integer ? g->i64[i] : static_cast<std::int64_t>(g->f64[i])));
  }
  if (d.values.empty()) return;
  d.source = "raw";
  d.unit = v->unit;
  d.available = true;
  if (d.dropped_invalid > 0) d.note = std::to_string(d.dropped_invalid) + " values <= 0 or not finite left out";
}

// Histogram counts = density x width x flights; bins with a lower edge <= 0 dropped.
void load_binned(TailData& d, const std::vector<ge::NamedArray>& results, const std::string& edges_name,
                 const std::string& density_name, const std::string& file, const std::string& why) {
  const ge::NamedArray* e = find(results, edges_name);
  const ge::NamedArray* p = find(results, density_name);
  const ge::NamedArray* fl = find(results, "flights");
  if (e == nullptr || p == nullptr || fl == nullptr || fl->size() != 1) {
    d.missing = why + "; no histogram either (needs results/" + edges_name + ", " + density_name + ", flights)";
    return;
  }
  const std::string where = file + ": /estimators/free-times/results/";
  require_vector(*e, false, where);
  require_vector(*p, false, where);
  const std::vector<double> edges = values_of(*e), dens = values_of(*p);
  for (std::size_t i = 0; i < edges.size(); ++i) {
    if (!std::isfinite(edges[i]) || (i > 0 && !(edges[i] > edges[i - 1]))) {
      throw UsageError(where + edges_name + "[" + std::to_string(i) + "] = " + g6(edges[i]) +
                       ": edges must be finite and increasing");
    }
  }
  if (edges.size() != dens.size() + 1)
    throw UsageError(file + ": /estimators/free-times/results/" + edges_name + " has " + std::to_string(edges.size()) +
                     " values, " + density_name + " " + std::to_string(dens.size()) +
                     " (need one more edge than bins)");
  const double flights = values_of(*fl)[0];
  for (std::size_t i = 0; i < dens.size(); ++i) {
    if (!(edges[i] > 0.0)) continue;
    const double c = dens[i] * (edges[i + 1] - edges[i]) * flights;
    if (d.edges.empty()) d.edges.push_back(edges[i]);
    d.edges.push_back(edges[i + 1]);
    d.counts.push_back(std::isfinite(c) && c > 0.0 ? c : 0.0);
  }
  double total = 0.0;
  for (double c : d.counts) total += c;
  if (d.counts.empty() || !(total > 0.0)) {
    d.missing = why + "; the histogram " + density_name + " is empty";
    d.edges.clear();
    d.counts.clear();
    return;
  }
  d.source = "binned";
  d.unit = e->unit;
  d.available = true;
  d.note = why + ": fitted the histogram " + density_name + " instead (counts = density x width x flights)";
}

TailFit fit_tail(const TailData& d, const gf::PowerLawOptions& po, std::size_t gof_reps, std::uint64_t gof_seed,
                 unsigned threads) {
  TailFit t;
  t.data = &d;
  if (!d.available) return t;
  const double w0 = wall_seconds();
  t.done = true;
  if (d.source == "raw") {
    const gf::Samples s{d.values, d.censored, d.groups};
    t.ml = gf::fit_power_law(s, po);
    t.seconds_fit = wall_seconds() - w0;
    if (t.ml.converged) {
      const double w1 = wall_seconds();
      if (gof_reps > 0) {
        gf::GofOptions go;
        go.replicates = gof_reps;
        go.seed = gof_seed;
        go.threads = threads;
        t.gof = gf::power_law_gof(s, t.ml, po, go);
        t.gof_done = true;
      } else {
        t.gof_note = "skipped (--gof 0)";
      }
      const double w2 = wall_seconds();
      t.seconds_gof = w2 - w1;
      t.cmp = gf::compare_power_law(s, t.ml);
      t.cmp_done = true;
      t.seconds_compare = wall_seconds() - w2;
    } else {
      t.gof_note = t.cmp_note = "not done: the power-law fit did not converge";
    }
  } else {
    t.binned = gf::fit_power_law_binned(gf::Histogram{d.edges, d.counts}, po);
    t.gof_note = t.cmp_note = "not available from a histogram (needs the raw values)";
  }
  t.seconds = wall_seconds() - w0;
  return t;
}

// --- whether a reported number's error can be used ------------------------------------
//
// A quantity is `converged` when its fit converged AND its error and interval
// are finite AND they rest on enough data: at least kMinTail uncensored values
// in a power-law tail, bootstrap replicates enough for a percentile interval
// (at least 5 beyond each end: 10 / (1 - level) successful, at most 10%
// failed), bootstrap groups (grains) at least kMinGroups, and, for the
// conductivity, input errors (Q_x, dT/dx, rho nu) whose block averaging
// converged in every fitted cell (the energy estimator's *_converged arrays).
// docs/cli.md "granular fit", "Converged flags", lists the rule of each key.
struct Verdict {
  bool converged = false;
  std::string why;  // when !converged: what is missing, one phrase
};

constexpr std::size_t kMinTail = 50;    // uncensored values in a tail (the x_min scan's own minimum)
constexpr std::size_t kMinGroups = 20;  // grains for a bootstrap over grains
constexpr std::size_t kMinCells = 3;    // cells of a proportional fit (ndf >= 2)

Verdict yes() { return {true, ""}; }
Verdict no(std::string why) { return {false, std::move(why)}; }

// Successful replicates a percentile interval at `level` needs: 5 beyond each end.
std::size_t min_replicates(double level) { return static_cast<std::size_t>(std::ceil(10.0 / (1.0 - level) - 1e-9)); }

// The bootstrap behind an interval: `requested` replicates, `ok` of them successful.
Verdict bootstrap_verdict(std::size_t requested, std::size_t ok, double level, const char* option) {
  const std::size_t need = min_replicates(level);
  if (requested == 0)
    return no(std::string("no bootstrap (") + option + " 0): the interval is asymptotic; use " + option + " " +
              std::to_string(std::max<std::size_t>(need, 200)));
  if (ok < need)
    return no(std::to_string(ok) + " successful bootstrap replicates, fewer than the " + std::to_string(need) + " a " +
              format("%g", 100.0 * level) + "% percentile interval needs (" + option + " " +
              std::to_string(std::max<std::size_t>(need, 200)) + ")");
  if (10 * (requested - std::min(requested, ok)) > requested)
    return no(std::to_string(requested - ok) + " of " + std::to_string(requested) +
              " bootstrap replicates failed (no admissible x_min): the interval is biased");
  return yes();
}

bool finite_estimate(const gf::Estimate& e) {
  return std::isfinite(e.value) && std::isfinite(e.sigma) && e.has_interval();
}

// alpha (and alpha_survival, alpha_density: the same fit).
Verdict tail_verdict(const TailFit& t, std::size_t boot, double level) {
  if (!t.done) return no("not fitted: " + (t.data->missing.empty() ? std::string("no data") : t.data->missing));
  if (!t.converged()) return no("the fit failed: " + t.message());
  if (!finite_estimate(t.alpha())) return no("its error or interval is not finite");
  const bool raw = t.data->source == "raw";
  const double observed = raw ? static_cast<double>(t.ml.n_tail - t.ml.n_tail_censored) : t.binned.n_tail;
  if (observed < static_cast<double>(kMinTail))
    return no(format("%.0f uncensored values in the tail, fewer than %zu", observed, kMinTail));
  if (raw && !t.data->groups.empty() && t.ml.n_groups < kMinGroups)
    return no(std::to_string(t.ml.n_groups) + " grains for the bootstrap over grains, fewer than " +
              std::to_string(kMinGroups));
  const std::size_t ok = raw ? t.ml.bootstrap_alpha.size() : t.binned.bootstrap_alpha.size();
  return bootstrap_verdict(boot, ok, level, "--bootstrap");
}

// x_min: the fit's, with the bootstrap spread of the re-selected x_min as its interval.
Verdict xmin_verdict(const Verdict& alpha, const TailFit& t) {
  if (!alpha.converged) return alpha;
  if (!t.x_min().has_interval()) return no("x_min has no bootstrap interval");
  return yes();
}

// The goodness-of-fit p: converged when its verdict (p <= 0.1 rules the power
// law out) holds within 2 binomial standard errors, sqrt(max(p(1-p), 1/N)/N)
// over N successful replicates (the 1/N floor: p = 0 or 1 from few replicates).
Verdict p_verdict(const TailFit& t, std::size_t gof) {
  if (!t.done || !t.converged()) return no("no power-law fit");
  if (!t.gof_done) return no(t.gof_note.empty() ? "not computed" : t.gof_note);
  if (!t.gof.converged) return no("the goodness of fit failed: " + t.gof.message);
  const double p = t.gof.p_value, n = static_cast<double>(t.gof.replicates);
  if (!std::isfinite(p) || n < 1.0) return no("p is not finite");
  if (10 * t.gof.failed > gof)
    return no(std::to_string(t.gof.failed) + " of " + std::to_string(gof) + " replicates failed");
  const double s = std::sqrt(std::max(p * (1.0 - p), 1.0 / n) / n);
  if (std::abs(p - 0.1) < 2.0 * s)
    return no(
        format("p = %.3g within 2 sigma (%.2g) of 0.1 with %.0f replicates: the verdict is undetermined (--gof %.0f)",
               p, s, n, std::max(4.0 * n, 200.0)));
  return yes();
}

json tail_json(const TailFit& t, const std::string& missing_line) {
  json j;
  const TailData& d = *t.data;
  j["quantity"] = d.label;
  j["convention"] = kConvention;
  if (!t.done) {
    j["done"] = false;
    j["message"] = missing_line;
    j["converged"] = false;
    return j;
  }
  j["done"] = true;
  j["source"] = d.source;
  j["unit"] = d.unit;
  j["method"] = t.method();
  j["note"] = d.note;
  j["converged"] = t.converged();
  j["message"] = t.message();
  j["alpha_density"] = estimate_json(t.alpha());
  j["alpha_survival"] = estimate_json(t.alpha_survival());
  j["x_min"] = estimate_json(t.x_min());
  j["seconds"] = {{"total", t.seconds},
                  {"fit_and_bootstrap", t.seconds_fit},
                  {"gof", t.seconds_gof},
                  {"comparisons", t.seconds_compare}};
  if (d.source == "raw") {
    const gf::PowerLawFit& f = t.ml;
    j["window"] = {{"x_min", num(f.x_min.value)},
                   {"x_max", nullptr},
                   {"n_tail", f.n_tail},
                   {"n_tail_censored", f.n_tail_censored}};
    j["n"] = f.n_total;
    j["n_censored"] = static_cast<std::size_t>(std::count(d.censored.begin(), d.censored.end(), 1));
    j["n_groups"] = f.n_groups;
    j["n_left_out"] = d.dropped_invalid;
    j["n_candidates"] = f.n_candidates;
    j["ks"] = num(f.ks);
    j["log_likelihood"] = num(f.log_likelihood);
    j["iterations"] = f.iterations;
    j["bootstrap_replicates"] = f.bootstrap_alpha.size();
    j["bootstrap_failed"] = f.bootstrap_failed;
  } else {
    const gf::BinnedPowerLawFit& f = t.binned;
    j["window"] = {{"x_min", num(f.x_min.value)},
                   {"x_max", num(d.edges.back())},
                   {"n_tail", num(f.n_tail)},
                   {"bins_tail", f.n_bins_tail}};
    j["n"] = num(f.n_total);
    j["ks"] = num(f.ks);
    j["log_likelihood"] = num(f.log_likelihood);
    j["iterations"] = f.iterations;
    j["bootstrap_replicates"] = f.bootstrap_alpha.size();
    j["bootstrap_failed"] = f.bootstrap_failed;
  }
  if (t.gof_done) {
    j["gof"] = {{"p_value", num(t.gof.p_value)},
                {"p_sigma", num(t.gof.p_sigma)},
                {"ks", num(t.gof.ks)},
                {"replicates", t.gof.replicates},
                {"failed", t.gof.failed},
                {"converged", t.gof.converged},
                {"message", t.gof.message},
                {"method",
                 "semi-parametric bootstrap (Clauset, Shalizi & Newman 2009, Sec. 4.1); p <= 0.1 rules the "
                 "power law out"}};
  } else {
    j["gof"] = {{"p_value", nullptr}, {"message", t.gof_note}};
  }
  json rows = json::array();
  if (t.cmp_done) {
    for (const gf::AlternativeFit& a : t.cmp.alternatives) {
      json par = json::object();
      for (std::size_t k = 0; k < a.parameters.size() && k < a.parameter_names.size(); ++k)
        par[a.parameter_names[k]] = num(a.parameters[k]);
      rows.push_back({{"alternative", gf::name(a.model)},
                      {"R", num(a.R)},
                      {"normalised_R", num(a.normalised_R)},
                      {"p", num(a.p_value)},
                      {"p_nested", num(a.p_nested)},
                      {"verdict", a.verdict},
                      {"parameters", par},
                      {"converged", a.converged},
                      {"message", a.message}});
    }
    j["comparisons_method"] =
        "Vuong likelihood ratio R = l_PL - l_alt above x_min (R > 0 favours the power law), sigma_R " +
        t.cmp.sigma_method + "; verdict at p < 0.1";
  } else {
    j["comparisons_method"] = t.cmp_note;
  }
  j["comparisons"] = rows;
  return j;
}

// --- the table ---------------------------------------------------------------------

void row(const std::string& what, const std::string& est, const std::string& iv, const std::string& window,
         const std::string& n, const std::string& status) {
  std::printf("%-34s %-26s %-22s %-30s %-12s %s\n", what.c_str(), est.c_str(), iv.c_str(), window.c_str(), n.c_str(),
              status.c_str());
}

// The status column: the fit and whether its error can be used.
std::string status_of(bool fit_converged, const std::string& message, const Verdict& v) {
  if (!fit_converged) return "FAILED: " + message;
  return v.converged ? "converged" : "NOT CONVERGED: " + v.why;
}

void print_tail(const TailFit& t, const Verdict& v, const Verdict& v_xmin, const Verdict& v_p) {
  const TailData& d = *t.data;
  const std::string name = d.prefix + " (" + d.label + (d.source == "raw" ? ", ML" : ", binned ML") + ")";
  const gf::Estimate& a = t.alpha();
  const gf::Estimate& x = t.x_min();
  const std::string window = d.symbol + " >= " + g6(x.value) + " " + interval(x.low, x.high, 3);
  const std::string n = d.source == "raw" ? std::to_string(t.ml.n_tail) + "/" + std::to_string(t.ml.n_total)
                                          : format("%.0f/%.0f", t.binned.n_tail, t.binned.n_total);
  row(name, pm(a.value, a.sigma), interval(a.low, a.high), window, n, status_of(t.converged(), t.message(), v));
  const gf::Estimate& as = t.alpha_survival();
  row("  alpha_survival = alpha - 1", pm(as.value, as.sigma), interval(as.low, as.high), "", "",
      v.converged ? "converged" : "NOT CONVERGED (as alpha)");
  if (v.converged && !v_xmin.converged) std::printf("  x_min: NOT CONVERGED: %s\n", v_xmin.why.c_str());
  if (!d.note.empty()) std::printf("  note: %s\n", d.note.c_str());
  if (d.source == "raw" && t.ml.n_tail_censored > 0)
    std::printf("  %zu of the tail's flights censored (still open at the end of their window)\n", t.ml.n_tail_censored);
  if (t.gof_done) {
    row("  goodness of fit", format("p = %.3g ± %.2g", t.gof.p_value, t.gof.p_sigma), "", "",
        std::to_string(t.gof.replicates),
        !t.gof.converged       ? "FAILED: " + t.gof.message
        : !v_p.converged       ? "NOT CONVERGED: " + v_p.why
        : t.gof.p_value <= 0.1 ? "power law ruled out (p <= 0.1)"
                               : "power law not ruled out");
  } else {
    row("  goodness of fit", "-", "", "", "", t.gof_note);
  }
  if (t.cmp_done) {
    for (const gf::AlternativeFit& alt : t.cmp.alternatives) {
      std::string est = format("R = %.3g, R/s = %.3g", alt.R, alt.normalised_R);
      std::string p = format("p = %.3g", alt.p_value);
      if (std::isfinite(alt.p_nested)) p += format(", nested %.2g", alt.p_nested);
      row("  vs " + std::string(gf::name(alt.model)), est, p, "", "",
          alt.converged ? alt.verdict : "FAILED: " + alt.message);
    }
  } else {
    row("  likelihood ratios", "-", "", "", "", t.cmp_note);
  }
}

}  // namespace

CLI::App* add_fit_command(CLI::App& app, std::shared_ptr<FitOptions>& options) {
  options = std::make_shared<FitOptions>();
  FitOptions& o = *options;
  CLI::App* cmd = app.add_subcommand(
      "fit",
      "Fit the power laws of free times and free paths and the conductivity kappa from a results file.\n"
      "alpha is the density exponent (p(tau) ~ tau^-alpha, the paper's N(tau) and its 2.75); alpha_survival = alpha - "
      "1.\n"
      "Reads /estimators/free-times and /estimators/energy; fits what is there (docs/cli.md, docs/fits.md).");
  o.command = cmd;
  cmd->add_option("FILE", o.file, "Results file (granular run --out, granular estimate, granular merge)")->required();
  cmd->add_option("--json", o.json, "Also write every number to FILE (JSON)")->type_name("FILE");
  cmd->add_option("--bootstrap", o.bootstrap,
                  "Bootstrap replicates (power laws: over grains, x_min re-selected; kappa: over cells); 0 = none, "
                  "asymptotic intervals (default 200; --quick 20)")
      ->type_name("N")
      ->check(count_validator());
  cmd->add_option("--gof", o.gof, "Goodness-of-fit replicates; 0 = skip (default 100; --quick 10)")
      ->type_name("N")
      ->check(count_validator());
  cmd->add_option("--seed", o.seed, "Seed of every bootstrap (results depend only on it; default 1999)")
      ->type_name("S")
      ->check(seed_validator());
  cmd->add_option("--level", o.level, "Two-sided level of every interval (default 0.9)")->type_name("L");
  cmd->add_option("--xmin-range", o.xmin_range, "Free time: x_min candidates restricted to [LO, HI] (default: all)")
      ->type_name("LO,HI");
  cmd->add_option("--path-xmin-range", o.path_xmin_range,
                  "Free path: x_min candidates restricted to [LO, HI] (default: all)")
      ->type_name("LO,HI");
  cmd->add_option("--kappa-window", o.kappa_window, "Conductivity: cells with x in [LO, HI] only (default: all)")
      ->type_name("LO,HI");
  cmd->add_option("--slice", o.slice, "Conductivity: the energy slice nearest y = Y (default: the first)")
      ->type_name("Y");
  cmd->add_option("--threads", o.threads, "Threads of the bootstraps (0 = all cores; results do not depend on it)")
      ->type_name("N");
  cmd->add_flag("--quick", o.quick,
                "Few replicates (bootstrap 20, goodness of fit 10) unless given: for CI and a first look");
  return cmd;
}

namespace {

// The command in its steps, in order: options, load, the fits, the verdicts,
// the table, the JSON. The members are what one step hands to the next.
class FitCommand {
 public:
  explicit FitCommand(const FitOptions& options) : o(options), file(options.file) {}

  int run() {
    read_options();
    load();
    fit_tails();
    fit_paper_model();
    fit_conductivity();
    judge();
    print_table();
    converged_fits = (tau_fit.done && tau_fit.converged() ? 1 : 0) + (path_fit.done && path_fit.converged() ? 1 : 0) +
                     (sm_done && sm.converged ? 1 : 0) + (kappa_done && cond.kappa.converged ? 1 : 0);
    attempted = (tau_fit.done ? 1 : 0) + (path_fit.done ? 1 : 0) + (sm_done ? 1 : 0) + (kappa_done ? 1 : 0);
    if (!o.json.empty()) write_json();
    std::printf("\nfit time: %.2f s wall, %.2f s CPU\n", wall_seconds() - wall0, cpu_seconds() - cpu0);
    if (attempted == 0) {
      std::string what;
      for (const std::string& m : missing) what += (what.empty() ? "" : "; ") + m;
      throw UsageError(file + ": nothing to fit (" + what + ")");
    }
    if (converged_fits == 0) throw std::runtime_error(file + ": no fit converged (see the table)");
    return kExitOk;
  }

 private:
  // The replicate counts, the level and the ranges, checked.
  void read_options() {
    const bool boot_given = o.command != nullptr && o.command->count("--bootstrap") > 0;
    const bool gof_given = o.command != nullptr && o.command->count("--gof") > 0;
    slice_given = o.command != nullptr && o.command->count("--slice") > 0;
    boot = replicates_option(boot_given || !o.quick ? o.bootstrap : "20", "--bootstrap");
    gof = replicates_option(gof_given || !o.quick ? o.gof : "10", "--gof");
    if (!(o.level > 0.0 && o.level < 1.0)) throw UsageError("--level " + g6(o.level) + ": must be in (0, 1), e.g. 0.9");
    if (slice_given && !std::isfinite(o.slice)) throw UsageError("--slice " + g6(o.slice) + ": must be finite");
    if (!o.xmin_range.empty()) xr = parse_range(o.xmin_range, "--xmin-range");
    if (!o.path_xmin_range.empty()) pr = parse_range(o.path_xmin_range, "--path-xmin-range");
    if (!o.kappa_window.empty()) kw = parse_range(o.kappa_window, "--kappa-window");
    if (xr.first < 0.0) throw UsageError("--xmin-range " + o.xmin_range + ": need 0 <= LO < HI");
    if (pr.first < 0.0) throw UsageError("--path-xmin-range " + o.path_xmin_range + ": need 0 <= LO < HI");
  }

  // The free-times arrays of the file (raw values, else histograms).
  void load() {
    progress.start("step 1 of 5, reading " + file);
    contents = inspect(file);
    if (!contents.free_times && !contents.energy)
      throw UsageError(file +
                       ": holds neither free-times nor energy results (nothing to fit; run granular estimate "
                       "--estimators free-times,energy)");

    // ---- free times and free paths ----
    tau.key = "free_time", tau.label = "free time", tau.symbol = "tau", tau.prefix = "alpha";
    path.key = "free_path", path.label = "free path", path.symbol = "l", path.prefix = "path_alpha";
    std::vector<ge::NamedArray> ft_state;
    if (contents.free_times) {
      if (group_exists(file, "/estimators/free-times/state"))
        ft_state = io::read_arrays(file, "/estimators/free-times/state");
      if (group_exists(file, "/estimators/free-times/results"))
        ft_results = io::read_arrays(file, "/estimators/free-times/results");
      load_raw(tau, ft_state, "raw_time", file);
      load_raw(path, ft_state, "raw_path", file);
      if (!tau.available)
        load_binned(tau, ft_results, "tau_edges", "tau_density", file,
                    "no raw free times (state/raw_time absent or empty)");
      if (!path.available)
        load_binned(path, ft_results, "path_edges", "path_density", file,
                    "no raw free paths (state/raw_path absent or empty)");
      if (!tau.available) missing.push_back("free time: " + tau.missing + " in " + file);
      if (!path.available) missing.push_back("free path: " + path.missing + " in " + file);
    } else {
      tau.missing = path.missing = "not in " + file;
      missing.push_back("free-times: not in " + file);
    }
    // The raw values: a uniform sample of every flight of the run (raw_key
    // present: the estimator keeps the raw_cap smallest sample keys) or, in
    // older files, the first raw_cap flights. A uniform sample needs no weights.
    if (const ge::NamedArray* dr = find(ft_state, "raw_dropped"); dr != nullptr && dr->size() == 1)
      dropped_flights = values_of(*dr)[0];
    if (const ge::NamedArray* rt = find(ft_state, "raw_time")) kept_flights = static_cast<double>(rt->size());
    raw_sampled = find(ft_state, "raw_key") != nullptr;
    std::vector<ge::NamedArray>().swap(ft_state);  // the raw arrays are copied into tau and path: free them
  }

  // The free-time and free-path power laws.
  void fit_tails() {
    auto options_for = [&](std::pair<double, double> range, std::uint64_t seed) {
      gf::PowerLawOptions po;
      po.x_min.lo = range.first;
      po.x_min.hi = range.second;
      po.bootstrap.replicates = boot;
      po.bootstrap.level = o.level;
      po.bootstrap.seed = seed;
      po.bootstrap.threads = o.threads;
      return po;
    };
    progress.start(
        format("step 2 of 5, the free-time power law (%zu bootstrap, %zu goodness-of-fit replicates)", boot, gof));
    tau_fit = fit_tail(tau, options_for(xr, o.seed), gof, o.seed + 1, o.threads);
    progress.start("step 3 of 5, the free-path power law");
    path_fit = fit_tail(path, options_for(pr, o.seed + 2), gof, o.seed + 3, o.threads);
  }

  // The paper's model for the free times.
  void fit_paper_model() {
    progress.start("step 4 of 5, the paper's survival model of the free times");
    const double sm_w0 = wall_seconds();
    if (tau.available) {
      gf::SurvivalModelOptions so;
      so.level = o.level;
      so.bootstrap_replicates = boot;
      so.seed = o.seed + 4;
      if (tau.source == "raw") {
        // Points: the histogram's edges when the file has them, else 60 log-spaced points.
        std::vector<double> pts;
        if (const ge::NamedArray* e = find(ft_results, "tau_edges"))
          for (double v : values_of(*e))
            if (std::isfinite(v) && v > 0.0 && (pts.empty() || v > pts.back())) pts.push_back(v);
        if (pts.size() < 4) {
          const auto [mn, mx] = std::minmax_element(tau.values.begin(), tau.values.end());
          pts = *mx > *mn ? gf::log_edges(*mn, *mx, 59) : std::vector<double>{};
          sm_note = "points: 60 log-spaced tau between the smallest and largest free time";
        } else {
          sm_note = "points: the edges of results/tau_edges";
        }
        if (pts.size() >= 4) {
          sm = gf::fit_survival_model(gf::Samples{tau.values, tau.censored, tau.groups}, pts, so);
          sm_done = true;
          sm_source = "raw (N(tau) = n x Kaplan-Meier survival), interval: bootstrap over grains";
        }
      } else {
        gf::SurvivalCurve curve = gf::survival_curve(gf::Histogram{tau.edges, tau.counts});
        sm = gf::fit_survival_model(curve, so);
        sm_done = true;
        sm_source =
            "histogram (N at the lower edges), interval: covariance, too narrow (survival points are correlated)";
      }
    }

    sm_seconds = wall_seconds() - sm_w0;
  }

  // The conductivity from the energy estimator's slices.
  void fit_conductivity() {
    progress.start("step 5 of 5, the conductivity");
    if (contents.energy) {
      const std::vector<ge::NamedArray> er = io::read_arrays(file, "/estimators/energy/results");
      std::string absent;
      for (const char* n :
           {"x", "slice_y", "slice_heat_flux_collisional", "slice_heat_flux_collisional_err",
            "slice_temperature_gradient_x", "slice_temperature_gradient_x_err", "slice_rho_nu", "slice_rho_nu_err"}) {
        if (find(er, n) == nullptr) absent += (absent.empty() ? "" : ", ") + std::string(n);
      }
      if (!absent.empty()) {
        energy_missing = "energy: " + file + " has no " + absent + " in /estimators/energy/results";
      } else {
        fit_slices(er);
      }
    } else {
      energy_missing = "energy: not in " + file;
    }
    if (!energy_missing.empty()) missing.push_back(energy_missing);
  }

  // One slice's cells, and the two proportional fits through them.
  void fit_slices(const std::vector<ge::NamedArray>& er) {
    const std::vector<double> x = values_of(*find(er, "x")), ys = values_of(*find(er, "slice_y"));
    const std::size_t nx = x.size(), ns = ys.size();
    const auto& Q = *find(er, "slice_heat_flux_collisional");
    const auto& Qe = *find(er, "slice_heat_flux_collisional_err");
    const auto& G = *find(er, "slice_temperature_gradient_x");
    const auto& Ge = *find(er, "slice_temperature_gradient_x_err");
    const auto& R = *find(er, "slice_rho_nu");
    const auto& Re = *find(er, "slice_rho_nu_err");
    if (ns == 0) {
      energy_missing = "energy: no slices in " + file + " (run the energy estimator with --set slices=100)";
    } else {
      const auto check = [&](const ge::NamedArray& a, std::size_t comps) {
        if (a.size() != ns * nx * comps)
          throw UsageError(file + ": /estimators/energy/results/" + a.name + " has " + std::to_string(a.size()) +
                           " values, expected " + std::to_string(ns) + " slices x " + std::to_string(nx) + " cells" +
                           (comps > 1 ? " x 2" : ""));
      };
      check(Q, 2), check(Qe, 2), check(G, 1), check(Ge, 1), check(R, 1), check(Re, 1);
      if (slice_given) {
        for (std::size_t k = 1; k < ns; ++k)
          if (std::abs(ys[k] - o.slice) < std::abs(ys[slice_index] - o.slice)) slice_index = k;
      }
      slice_y = ys[slice_index];
      const std::vector<double> q = values_of(Q), qe = values_of(Qe), gg = values_of(G), ge_ = values_of(Ge),
                                rr = values_of(R), re = values_of(Re);
      // The block-averaging flags of the inputs' errors (1: converged); an array
      // absent from the file leaves its cells' convergence unknown (not converged).
      const auto flags = [&](const char* name, std::size_t comps) -> std::vector<double> {
        const ge::NamedArray* a = find(er, name);
        if (a == nullptr) {
          inputs_unknown += (inputs_unknown.empty() ? "" : ", ") + std::string(name);
          return {};
        }
        if (a->size() != ns * nx * comps)
          throw UsageError(file + ": /estimators/energy/results/" + name + " has " + std::to_string(a->size()) +
                           " values, expected " + std::to_string(ns * nx * comps));
        return values_of(*a);
      };
      const std::vector<double> qc = flags("slice_heat_flux_collisional_converged", 2),
                                gc = flags("slice_temperature_gradient_x_converged", 1),
                                rc = flags("slice_rho_nu_converged", 1);
      std::vector<gf::ConductivityCell> cells;
      for (std::size_t ix = 0; ix < nx; ++ix) {
        const std::size_t i = slice_index * nx + ix;
        gf::ConductivityCell c;
        c.x = x[ix];
        c.q = q[2 * i];
        c.q_err = qe[2 * i];
        c.grad_t = gg[i];
        c.grad_t_err = ge_[i];
        if (!(std::isfinite(c.x) && std::isfinite(c.q) && std::isfinite(c.grad_t) && std::isfinite(c.q_err) &&
              c.q_err > 0.0 && std::isfinite(c.grad_t_err) && c.grad_t_err >= 0.0)) {
          ++cells_dropped;
          continue;
        }
        if (std::isfinite(rr[i]) && std::isfinite(re[i]) && re[i] >= 0.0) {
          c.rho_fc = rr[i];
          c.rho_fc_err = re[i];
        } else {
          ++cells_no_rho;
        }
        cells.push_back(c);
        const bool qg_ok = !qc.empty() && !gc.empty() && qc[2 * i] == 1.0 && gc[i] == 1.0;
        cell_inputs_converged.push_back(qg_ok);
        cell_rho_converged.push_back(qg_ok && !rc.empty() && rc[i] == 1.0);
      }
      gf::ConductivityOptions co;
      co.x_lo = kw.first;
      co.x_hi = kw.second;
      co.level = o.level;
      co.bootstrap_replicates = boot;
      co.seed = o.seed + 5;
      cond = gf::fit_conductivity(cells, co);
      kappa_done = true;
      q_unit = Q.unit, g_unit = G.unit, r_unit = R.unit;
      if (q_unit == "mass length/time^3" && g_unit == "length/time^2")
        kappa_unit = "mass/time";
      else
        kappa_unit = "(" + q_unit + ")/(" + g_unit + ")";
      if (kappa_unit == "mass/time" && r_unit == "mass/(length^2 time)")
        ratio_unit = "length^2";
      else
        ratio_unit = "(" + kappa_unit + ")/(" + r_unit + ")";
    }
  }

  // The convergence of every reported quantity.
  void judge() {
    progress.clear();
    // ---- convergence of every reported quantity ----
    v_alpha = tail_verdict(tau_fit, boot, o.level);
    v_path = tail_verdict(path_fit, boot, o.level);
    v_alpha_xmin = xmin_verdict(v_alpha, tau_fit);
    v_path_xmin = xmin_verdict(v_path, path_fit);
    v_alpha_p = p_verdict(tau_fit, gof);
    v_path_p = p_verdict(path_fit, gof);
    v_sm = no("not fitted: " + (tau.missing.empty() ? std::string("too few points") : tau.missing));
    if (sm_done) {
      if (!sm.converged)
        v_sm = no("the fit failed: " + sm.message);
      else if (!finite_estimate(sm.alpha_density))
        v_sm = no("its error or interval is not finite");
      else if (sm.ndf < 1)
        v_sm = no(std::to_string(sm.points) + " points for 3 parameters");
      else if (tau.source != "raw")
        v_sm = no("interval from the covariance of correlated survival points (a histogram): too narrow");
      else
        v_sm = bootstrap_verdict(boot, sm.bootstrap_alpha.size(), o.level, "--bootstrap");
    }
    // kappa and kappa/(rho f_c): the fit, and the inputs of every fitted cell.
    const auto cond_verdict = [&](const gf::ProportionalFit& f, const std::vector<bool>& inputs, bool ratio) {
      if (!kappa_done) return no(energy_missing.empty() ? std::string("not fitted") : energy_missing);
      if (!f.converged) return no("the fit failed: " + f.message);
      if (!finite_estimate(f.slope)) return no("its error or interval is not finite");
      if (f.cells < kMinCells) return no(std::to_string(f.cells) + " cells, fewer than " + std::to_string(kMinCells));
      if (!inputs_unknown.empty())
        return no(file + " has no " + inputs_unknown + ": the input errors' convergence is unknown");
      std::size_t used = 0, bad = 0;
      for (std::size_t k = 0; k < cond.cells.size() && k < inputs.size(); ++k) {
        if (cond.cells[k].verdict == gf::CellVerdict::outside_window) continue;
        if (ratio && !std::isfinite(cond.cells[k].rho_fc)) continue;
        ++used;
        if (!inputs[k]) ++bad;
      }
      if (bad > 0)
        return no(std::to_string(bad) + " of " + std::to_string(used) + " fitted cells have input errors (Q_x, dT/dx" +
                  (ratio ? ", rho nu" : "") + ") whose block averaging did not converge: run longer");
      return yes();
    };
    v_kappa = cond_verdict(cond.kappa, cell_inputs_converged, false);
    v_ratio = cond_verdict(cond.ratio, cell_rho_converged, true);
  }

  void print_table() {
    std::printf("granular fit: %s\n", file.c_str());
    std::printf("convention: %s\n", kConvention);
    std::printf("intervals: %g%% two-sided; bootstrap %zu replicates, goodness of fit %zu, seed %llu\n\n",
                100.0 * o.level, boot, gof, static_cast<unsigned long long>(o.seed));
    std::printf("window: the range fitted; after x_min, its bootstrap interval. n: in the tail / in all.\n");
    row("fit", "estimate ± sigma", format("%g%% interval", 100.0 * o.level), "window", "n", "status");
    if (tau_fit.done) print_tail(tau_fit, v_alpha, v_alpha_xmin, v_alpha_p);
    if (sm_done) {
      row("alpha (free time, paper's model)", pm(sm.alpha_density.value, sm.alpha_density.sigma),
          interval(sm.alpha_density.low, sm.alpha_density.high),
          "tau in [" + g6(sm.tau_lo) + ", " + g6(sm.tau_hi) + "]", std::to_string(sm.points) + " pts",
          status_of(sm.converged, sm.message, v_sm));
      row("  alpha_survival = alpha - 1", pm(sm.alpha_survival.value, sm.alpha_survival.sigma),
          interval(sm.alpha_survival.low, sm.alpha_survival.high), "", "",
          v_sm.converged ? "converged" : "NOT CONVERGED (as alpha)");
      std::printf(
          "  survival N(tau) = A (1 + tau/tau0)^-alpha_survival, density ~ (1 + tau/tau0)^-alpha, by weighted "
          "least squares (comparison only; ML above is primary): "
          "tau0 = %s, chi2/ndf = %s/%d%s; from %s\n",
          pm(sm.tau0.value, sm.tau0.sigma).c_str(), g6(sm.chi2).c_str(), sm.ndf,
          sm.ndf > 0 && sm.chi2 > 3.0 * sm.ndf ? " (the model does not describe these points)" : "", sm_source.c_str());
    }
    if (path_fit.done) print_tail(path_fit, v_path, v_path_xmin, v_path_p);
    if (std::isfinite(dropped_flights) && dropped_flights > 0) {
      if (raw_sampled)
        std::printf(
            "free-times: the raw values are a uniform sample of %.0f of the run's %.0f flights (raw_cap); the "
            "histograms hold them all\n",
            kept_flights, kept_flights + dropped_flights);
      else
        std::printf(
            "free-times: %.0f flights not recorded (raw_dropped: this file keeps the first raw_cap flights, "
            "not a sample of the whole run)\n",
            dropped_flights);
    }
    if (kappa_done) {
      const gf::ProportionalFit& k = cond.kappa;
      row("kappa (Q_x = -kappa dT/dx)", pm(k.slope.value, k.slope.sigma), interval(k.slope.low, k.slope.high),
          "x in [" + g6(cond.x_lo) + ", " + g6(cond.x_hi) + "]", std::to_string(k.cells) + " cells",
          status_of(k.converged, k.message, v_kappa));
      std::printf("  slice y = %s; kappa in %s; chi2/ndf = %s/%d (p = %s%s); bootstrap over cells %s\n",
                  g6(slice_y).c_str(), kappa_unit.c_str(), g6(k.chi2).c_str(), k.ndf, g6(k.p_value).c_str(),
                  k.p_value < 0.01 ? ": one kappa does not describe the window" : "",
                  interval(k.slope_bootstrap.low, k.slope_bootstrap.high).c_str());
      const gf::ProportionalFit& r = cond.ratio;
      row("kappa/(rho f_c) (paper: 1)", pm(r.slope.value, r.slope.sigma), interval(r.slope.low, r.slope.high), "",
          std::to_string(r.cells) + " cells", status_of(r.converged, r.message, v_ratio));
      std::printf("  Q_x = -c rho nu dT/dx, c in %s; chi2/ndf = %s/%d (p = %s)\n", ratio_unit.c_str(),
                  g6(r.chi2).c_str(), r.ndf, g6(r.p_value).c_str());
      std::printf("  cells: %s\n", cond.summary.c_str());
      if (cells_dropped > 0)
        std::printf("  %zu cells left out: Q_x or dT/dx undefined, or without an error bar\n", cells_dropped);
      if (cells_no_rho > 0) std::printf("  %zu cells without rho nu (no comparison there)\n", cells_no_rho);
    }
    for (const std::string& m : missing) std::printf("%s\n", m.c_str());

    // Every reported quantity and its flag (the JSON's <key>_converged), in table order.
    verdicts = {{"alpha", &v_alpha},
                {"alpha_xmin", &v_alpha_xmin},
                {"alpha_p_value", &v_alpha_p},
                {"alpha_paper_model", &v_sm},
                {"path_alpha", &v_path},
                {"path_alpha_xmin", &v_path_xmin},
                {"path_alpha_p_value", &v_path_p},
                {"kappa", &v_kappa},
                {"kappa_over_rho_fc", &v_ratio}};
    {
      std::string bad;
      for (const auto& [key, v] : verdicts) {
        const bool attempted_here = key.rfind("kappa", 0) == 0   ? kappa_done
                                    : key.rfind("path", 0) == 0  ? path_fit.done
                                    : key == "alpha_paper_model" ? sm_done
                                                                 : tau_fit.done;
        if (attempted_here && !v->converged) bad += (bad.empty() ? "" : ", ") + key;
      }
      std::printf("\nconverged: %s\n",
                  bad.empty() ? "every fitted quantity" : ("all but " + bad + " (see the status column)").c_str());
    }
  }

  json paper_model_json() const {
    if (sm_done) {
      return {
          {"quantity", "free time"},
          {"model",
           "survival N(tau) = A (1 + tau/tau0)^-alpha_survival; density ~ (1 + tau/tau0)^-alpha_density, "
           "alpha_density = alpha_survival + 1 (the paper's alpha)"},
          {"method", "weighted least squares on ln N (Poisson weights), Ceres; for comparison with the paper's figure"},
          {"source", sm_source},
          {"points_note", sm_note},
          {"alpha_survival", estimate_json(sm.alpha_survival)},
          {"alpha_density", estimate_json(sm.alpha_density)},
          {"tau0", estimate_json(sm.tau0)},
          {"amplitude", estimate_json(sm.amplitude)},
          {"window", {{"tau_lo", num(sm.tau_lo)}, {"tau_hi", num(sm.tau_hi)}, {"points", sm.points}}},
          {"n", sm.points},
          {"chi2", num(sm.chi2)},
          {"ndf", sm.ndf},
          {"converged", sm.converged},
          {"message", sm.message},
          {"seconds", sm_seconds}};
    } else {
      return {{"done", false},
              {"converged", false},
              {"message", tau.missing.empty() ? "too few points" : "free time: " + tau.missing}};
    }
  }

  json conductivity_json() const {
    if (kappa_done) {
      const auto prop = [](const gf::ProportionalFit& p) {
        return json{{"estimate", estimate_json(p.slope)},
                    {"bootstrap", estimate_json(p.slope_bootstrap)},
                    {"n", p.cells},
                    {"chi2", num(p.chi2)},
                    {"ndf", p.ndf},
                    {"p_value", num(p.p_value)},
                    {"iterations", p.iterations},
                    {"converged", p.converged},
                    {"message", p.message}};
      };
      json cells = json::array();
      for (const gf::CellComparison& c : cond.cells)
        cells.push_back({{"x", num(c.x)},
                         {"kappa", num(c.kappa)},
                         {"kappa_err", num(c.kappa_err)},
                         {"rho_fc", num(c.rho_fc)},
                         {"rho_fc_err", num(c.rho_fc_err)},
                         {"ratio", num(c.ratio)},
                         {"ratio_err", num(c.ratio_err)},
                         {"z", num(c.z)},
                         {"verdict", gf::name(c.verdict)}});
      json ranges = json::array();
      for (const gf::CellRange& r : cond.ranges)
        ranges.push_back({{"verdict", gf::name(r.verdict)},
                          {"x_first", num(r.x_first)},
                          {"x_last", num(r.x_last)},
                          {"cells", r.cells}});
      return {{"relation", "Q_x = -kappa dT/dx, and Q_x = -c (rho f_c) dT/dx with rho f_c = rho nu (f_c per grain)"},
              {"method",
               "errors-in-variables (Deming) fit through the origin with Ceres; sigma from ceres::Covariance, "
               "interval value -+ z sigma; second interval: percentile bootstrap over cells"},
              {"inputs",
               "/estimators/energy/results: slice_heat_flux_collisional[..., 0], slice_temperature_gradient_x, "
               "slice_rho_nu (with _err)"},
              {"slice_y", num(slice_y)},
              {"slice_index", slice_index},
              {"window", {{"x_lo", num(cond.x_lo)}, {"x_hi", num(cond.x_hi)}, {"cells", cond.kappa.cells}}},
              {"kappa_unit", kappa_unit},
              {"ratio_unit", ratio_unit},
              {"kappa", prop(cond.kappa)},
              {"kappa_over_rho_fc", prop(cond.ratio)},
              {"cells_left_out", cells_dropped},
              {"cells_without_rho_fc", cells_no_rho},
              {"cells_hold", cond.cells_hold},
              {"cells_fail", cond.cells_fail},
              {"cells_unresolved", cond.cells_unresolved},
              {"verdict_rule",
               "holds: |z| <= 2; fails: |z| > 2; unresolved: |dT/dx| < 2 sigma; "
               "z = (Q + rho f_c g) / sqrt(sQ^2 + (rho f_c sg)^2 + (g s_rhofc)^2)"},
              {"ranges", ranges},
              {"cells", cells},
              {"summary", cond.summary},
              {"converged", cond.converged},
              {"message", cond.message}};
    } else {
      return {{"done", false}, {"converged", false}, {"message", energy_missing}};
    }
  }

  // The top-level keys of one power-law tail (prefix p: "alpha", "path_alpha").
  static void top_tail(json& j, const TailFit& t, const std::string& p) {
    const bool ok = t.done;
    j[p] = ok ? num(t.alpha().value) : json(nullptr);
    j[p + "_sigma"] = ok ? num(t.alpha().sigma) : json(nullptr);
    j[p + "_low"] = ok ? num(t.alpha().low) : json(nullptr);
    j[p + "_high"] = ok ? num(t.alpha().high) : json(nullptr);
    // p is the density exponent; p_density* repeat it (kept for older readers).
    j[p + "_density"] = ok ? num(t.alpha().value) : json(nullptr);
    j[p + "_density_low"] = ok ? num(t.alpha().low) : json(nullptr);
    j[p + "_density_high"] = ok ? num(t.alpha().high) : json(nullptr);
    j[p + "_survival"] = ok ? num(t.alpha_survival().value) : json(nullptr);
    j[p + "_survival_sigma"] = ok ? num(t.alpha_survival().sigma) : json(nullptr);
    j[p + "_survival_low"] = ok ? num(t.alpha_survival().low) : json(nullptr);
    j[p + "_survival_high"] = ok ? num(t.alpha_survival().high) : json(nullptr);
    j[p + "_xmin"] = ok ? num(t.x_min().value) : json(nullptr);
    j[p + "_xmin_low"] = ok ? num(t.x_min().low) : json(nullptr);
    j[p + "_xmin_high"] = ok ? num(t.x_min().high) : json(nullptr);
    j[p + "_p_value"] = t.gof_done ? num(t.gof.p_value) : json(nullptr);
    j[p + "_source"] = ok ? json(t.data->source) : json(nullptr);
  }

  // <key>_converged for every reported key, and why each family is not.
  void add_convergence(json& j) const {
    // <key>_converged for every reported key (the same flag for keys of one fit).
    const auto flag = [](json& j, const std::string& key, const Verdict& v) { j[key + "_converged"] = v.converged; };
    for (const char* p : {"alpha", "path_alpha"}) {
      const bool path_p = std::strcmp(p, "path_alpha") == 0;
      const Verdict& v = path_p ? v_path : v_alpha;
      flag(j, p, v);
      flag(j, std::string(p) + "_density", v);
      flag(j, std::string(p) + "_survival", v);
      flag(j, std::string(p) + "_xmin", path_p ? v_path_xmin : v_alpha_xmin);
      flag(j, std::string(p) + "_p_value", path_p ? v_path_p : v_alpha_p);
    }
    flag(j, "alpha_paper_model", v_sm);
    flag(j, "alpha_paper_model_survival", v_sm);
    flag(j, "kappa", v_kappa);
    flag(j, "kappa_over_rho_fc", v_ratio);
    // Why each family is not converged ("" when it is).
    json conv = json::object();
    for (const auto& [key, v] : verdicts) conv[key] = {{"converged", v->converged}, {"why", v->why}};
    j["convergence"] = conv;
    j["convergence_rule"] =
        "converged: the fit converged, its error and interval are finite, and they rest on enough data: >= " +
        std::to_string(kMinTail) + " uncensored values in a tail, >= " + std::to_string(min_replicates(o.level)) +
        " successful bootstrap replicates (5 beyond each end of the " + format("%g", 100.0 * o.level) +
        "% interval) with <= 10% failed, >= " + std::to_string(kMinGroups) +
        " grains, >= " + std::to_string(kMinCells) +
        " cells whose input errors (energy *_converged) converged; p: its verdict at 0.1 "
        "holds within 2 binomial sigma";
  }

  void write_json() const {
    json j;
    j["file"] = file;
    j["tool"] = std::string("granular fit (granular ") + granular::kVersion + ")";
    j["convention"] = kConvention;
    j["level"] = o.level;
    j["bootstrap"] = boot;
    j["gof_replicates"] = gof;
    j["seed"] = o.seed;
    top_tail(j, tau_fit, "alpha");
    top_tail(j, path_fit, "path_alpha");
    // The survival model's density exponent (alpha_survival + 1), comparable with the paper.
    j["alpha_paper_model"] = sm_done ? num(sm.alpha_density.value) : json(nullptr);
    j["alpha_paper_model_low"] = sm_done ? num(sm.alpha_density.low) : json(nullptr);
    j["alpha_paper_model_high"] = sm_done ? num(sm.alpha_density.high) : json(nullptr);
    j["alpha_paper_model_survival"] = sm_done ? num(sm.alpha_survival.value) : json(nullptr);
    j["kappa"] = kappa_done ? num(cond.kappa.slope.value) : json(nullptr);
    j["kappa_sigma"] = kappa_done ? num(cond.kappa.slope.sigma) : json(nullptr);
    j["kappa_low"] = kappa_done ? num(cond.kappa.slope.low) : json(nullptr);
    j["kappa_high"] = kappa_done ? num(cond.kappa.slope.high) : json(nullptr);
    j["kappa_over_rho_fc"] = kappa_done ? num(cond.ratio.slope.value) : json(nullptr);
    j["kappa_over_rho_fc_sigma"] = kappa_done ? num(cond.ratio.slope.sigma) : json(nullptr);
    j["kappa_over_rho_fc_low"] = kappa_done ? num(cond.ratio.slope.low) : json(nullptr);
    j["kappa_over_rho_fc_high"] = kappa_done ? num(cond.ratio.slope.high) : json(nullptr);
    add_convergence(j);
    json fits;
    fits["free_time"] = tail_json(tau_fit, tau.missing.empty() ? "" : "free time: " + tau.missing);
    fits["free_path"] = tail_json(path_fit, path.missing.empty() ? "" : "free path: " + path.missing);
    if (std::isfinite(dropped_flights)) {
      fits["free_time"]["flights_not_recorded"] = dropped_flights;
      fits["free_time"]["raw_sample"] = dropped_flights == 0 ? "all" : raw_sampled ? "uniform" : "first";
      if (std::isfinite(kept_flights)) fits["free_time"]["flights_total"] = kept_flights + dropped_flights;
    }
    fits["paper_model"] = paper_model_json();
    fits["conductivity"] = conductivity_json();
    j["fits"] = fits;
    j["missing"] = missing;
    j["fits_attempted"] = attempted;
    j["fits_converged"] = converged_fits;
    j["seconds"] = wall_seconds() - wall0;
    j["cpu_seconds"] = cpu_seconds() - cpu0;
    replace_file(o.json, j.dump(2) + "\n");
  }

  const FitOptions& o;
  const std::string& file;
  const double wall0 = wall_seconds(), cpu0 = cpu_seconds();
  // One line per interval in a log (progress.hpp): the steps, in order.
  Progress progress{"granular fit", false};
  // the options
  bool slice_given = false;
  std::size_t boot = 0, gof = 0;
  std::pair<double, double> xr{0.0, kInf}, pr{0.0, kInf}, kw{-kInf, kInf};
  // the file
  FileContents contents;
  std::vector<std::string> missing;  // "free-times: not in FILE", ...
  TailData tau, path;
  std::vector<ge::NamedArray> ft_results;
  double dropped_flights = kNaN, kept_flights = kNaN;
  bool raw_sampled = false;
  // the fits
  TailFit tau_fit, path_fit;
  bool sm_done = false;
  gf::SurvivalModelFit sm;
  std::string sm_source, sm_note;
  double sm_seconds = 0;
  bool kappa_done = false;
  gf::ConductivityFit cond;
  std::string energy_missing;
  double slice_y = kNaN;
  std::size_t slice_index = 0, cells_dropped = 0, cells_no_rho = 0;
  std::string q_unit, g_unit, r_unit, kappa_unit = "(Q unit)/(dT/dx unit)", ratio_unit = "";
  std::vector<bool> cell_inputs_converged, cell_rho_converged;  // per fitted cell, input order
  std::string inputs_unknown;                                   // *_converged arrays the file lacks
  // the verdicts
  Verdict v_alpha, v_path, v_alpha_xmin, v_path_xmin, v_alpha_p, v_path_p, v_sm, v_kappa, v_ratio;
  std::vector<std::pair<std::string, const Verdict*>> verdicts;  // every reported quantity's, in table order
  std::size_t converged_fits = 0, attempted = 0;
};

}  // namespace

int fit_command(const FitOptions& o) { return FitCommand(o).run(); }

}  // namespace granular::cli
