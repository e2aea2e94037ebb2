// granular fit: the output of FitCommand, the table on standard output and
// the JSON file (--json); docs/cli.md "granular fit" lists every key.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "fit_command.hpp"
#include "granular/version.hpp"

namespace granular::cli::fit_detail {
namespace {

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

void FitCommand::print_table() {
  std::printf("granular fit: %s\n", file.c_str());
  std::printf("convention: %s\n", kConvention);
  std::printf("intervals: %g%% two-sided; bootstrap %zu replicates, goodness of fit %zu, seed %llu\n\n",
              100.0 * o.level, boot, gof, static_cast<unsigned long long>(o.seed));
  std::printf("window: the range fitted; after x_min, its bootstrap interval. n: in the tail / in all.\n");
  row("fit", "estimate ± sigma", format("%g%% interval", 100.0 * o.level), "window", "n", "status");
  if (tau_fit.done) print_tail(tau_fit, v_alpha, v_alpha_xmin, v_alpha_p);
  if (sm_done) {
    row("alpha (free time, paper's model)", pm(sm.alpha_density.value, sm.alpha_density.sigma),
        interval(sm.alpha_density.low, sm.alpha_density.high), "tau in [" + g6(sm.tau_lo) + ", " + g6(sm.tau_hi) + "]",
        std::to_string(sm.points) + " pts", status_of(sm.converged, sm.message, v_sm));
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
    std::printf("  Q_x = -c rho nu dT/dx, c in %s; chi2/ndf = %s/%d (p = %s)\n", ratio_unit.c_str(), g6(r.chi2).c_str(),
                r.ndf, g6(r.p_value).c_str());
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

json FitCommand::paper_model_json() const {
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

json FitCommand::conductivity_json() const {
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
void FitCommand::top_tail(json& j, const TailFit& t, const std::string& p) {
  // Each estimate as <p><name> (its value), <p><name>_sigma (where listed),
  // _low, _high; null when the fit was not done (then t.data may be unset).
  // p is the density exponent; p_density* repeat it (kept for older readers).
  using Get = const gf::Estimate& (TailFit::*)() const;
  struct Row {
    const char* name;
    Get get;
    bool sigma;
  };
  static constexpr Row kRows[] = {{"", &TailFit::alpha, true},
                                  {"_density", &TailFit::alpha, false},
                                  {"_survival", &TailFit::alpha_survival, true},
                                  {"_xmin", &TailFit::x_min, false}};
  for (const Row& r : kRows) {
    const gf::Estimate* e = t.done ? &(t.*r.get)() : nullptr;
    const std::string k = p + r.name;
    j[k] = e ? num(e->value) : json(nullptr);
    if (r.sigma) j[k + "_sigma"] = e ? num(e->sigma) : json(nullptr);
    j[k + "_low"] = e ? num(e->low) : json(nullptr);
    j[k + "_high"] = e ? num(e->high) : json(nullptr);
  }
  j[p + "_p_value"] = t.gof_done ? num(t.gof.p_value) : json(nullptr);
  j[p + "_source"] = t.done ? json(t.data->source) : json(nullptr);
}

// <key>_converged for every reported key, and why each family is not.
void FitCommand::add_convergence(json& j) const {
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
      "% interval) with <= 10% failed, >= " + std::to_string(kMinGroups) + " grains, >= " + std::to_string(kMinCells) +
      " cells whose input errors (energy *_converged) converged; p: its verdict at 0.1 "
      "holds within 2 binomial sigma";
}

void FitCommand::write_json() const {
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

}  // namespace granular::cli::fit_detail
