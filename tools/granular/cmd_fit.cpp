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
#include <limits>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "fit_command.hpp"
#include "granular/io/results.hpp"

namespace granular::cli {
namespace fit_detail {

std::string g6(double v) { return std::isfinite(v) ? format("%.6g", v) : (std::isinf(v) ? "inf" : "-"); }

std::size_t min_replicates(double level) { return static_cast<std::size_t>(std::ceil(10.0 / (1.0 - level) - 1e-9)); }

namespace {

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

// The raw arrays as the fits read them: values finite, one censoring flag and
// one grain per value (when stored), grains in range. `where` ends in "state/".
void check_raw(const ge::NamedArray& values, const ge::NamedArray* c, const ge::NamedArray* g, const std::string& name,
               const std::string& where) {
  const ge::NamedArray* v = &values;
  const std::size_t n = v->size();
  require_vector(*v, false, where);
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(v->f64[i]))
      throw UsageError(where + name + "[" + std::to_string(i) +
                       "] = " + (std::isnan(v->f64[i]) ? std::string("nan") : g6(v->f64[i])) + ": not finite");
  }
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
}

// Raw values of `name` from the free-times state, with censoring and grains.
void load_raw(TailData& d, const std::vector<ge::NamedArray>& state, const std::string& name, const std::string& file) {
  const ge::NamedArray* v = find(state, name);
  if (v == nullptr || v->size() == 0) return;
  const std::size_t n = v->size();
  const std::string where = file + ": /estimators/free-times/state/";
  const ge::NamedArray* c = find(state, "raw_censored");
  const ge::NamedArray* g = find(state, "raw_grain");
  check_raw(*v, c, g, name, where);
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

Verdict yes() { return {true, ""}; }
Verdict no(std::string why) { return {false, std::move(why)}; }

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

}  // namespace

int FitCommand::run() {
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

// The replicate counts, the level and the ranges, checked.
void FitCommand::read_options() {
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
void FitCommand::load() {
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
void FitCommand::fit_tails() {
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
void FitCommand::fit_paper_model() {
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
      sm_source = "histogram (N at the lower edges), interval: covariance, too narrow (survival points are correlated)";
    }
  }

  sm_seconds = wall_seconds() - sm_w0;
}

// The conductivity from the energy estimator's slices.
void FitCommand::fit_conductivity() {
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
void FitCommand::fit_slices(const std::vector<ge::NamedArray>& er) {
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
    return;
  }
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
  set_units(Q.unit, G.unit, R.unit);
}

void FitCommand::set_units(const std::string& q, const std::string& g, const std::string& r) {
  q_unit = q, g_unit = g, r_unit = r;
  if (q_unit == "mass length/time^3" && g_unit == "length/time^2")
    kappa_unit = "mass/time";
  else
    kappa_unit = "(" + q_unit + ")/(" + g_unit + ")";
  if (kappa_unit == "mass/time" && r_unit == "mass/(length^2 time)")
    ratio_unit = "length^2";
  else
    ratio_unit = "(" + kappa_unit + ")/(" + r_unit + ")";
}

// The convergence of every reported quantity.
void FitCommand::judge() {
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

}  // namespace fit_detail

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

int fit_command(const FitOptions& o) { return fit_detail::FitCommand(o).run(); }

}  // namespace granular::cli
