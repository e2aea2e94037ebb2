// granular fits — likelihood-ratio comparison of the power-law tail with
// lognormal, exponential and power law with exponential cut-off (Clauset,
// Shalizi & Newman 2009, Sec. 5 and Appendix C; Vuong, Econometrica 57, 307
// (1989)).
//
// Every model is conditioned on the window x >= L = x_min and written in
// y = x / L (so parameters are dimensionless while fitting):
//   power law        ln p = ln(a-1) - a ln y - ln L,            ln S = -(a-1) ln y
//   exponential      ln p = ln l - l (y-1) - ln L,              ln S = -l (y-1)        (l = lambda L)
//   lognormal        ln p = (b-1) t - c t^2 - ln Z(b, c) - ln L,  t = ln y, b = mu'/s^2, c = 1/(2 s^2)
//                    (a normal in t truncated to t >= 0; see log_z_truncated_normal)
//   truncated PL     ln p = -a ln y - B y - ln Z - ln L,        Z = B^(a-1) Gamma(1-a, B)
//                    ln S = ln Gamma(1-a, B y) - ln Gamma(1-a, B)                    (B = lambda L)
// Observed samples enter through sufficient statistics (n, sum ln y,
// sum ln^2 y, sum y), so a fit costs O(censored) per evaluation; the
// pointwise log-likelihoods for Vuong's variance are evaluated once.
#include "granular/fit/powerlaw.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>
#include <sstream>
#include <unordered_map>

#include <gsl/gsl_sf_erf.h>

#include "detail.hpp"
#include "minimise.hpp"

namespace granular::fit {

using detail::fmt;

const char* name(Alternative a) {
  switch (a) {
    case Alternative::lognormal:
      return "lognormal";
    case Alternative::exponential:
      return "exponential";
    case Alternative::truncated_power_law:
      return "truncated power law";
  }
  return "?";
}

void CompareOptions::validate() const {
  if (!(p_threshold > 0.0 && p_threshold < 1.0))
    throw std::invalid_argument("CompareOptions.p_threshold = " + fmt(p_threshold) + ": must be in (0, 1)");
  solver.validate("CompareOptions");
}

// ln Gamma(s, x) for real s and x > 0.
//   x >= max(2, s + 1): Lentz's continued fraction (Numerical Recipes 6.2.7),
//   x < 1/2, s <= 1:    Gamma(s) minus the series of gamma(s, x) (not within 1e-6 of a pole),
//   s > 1, x < s + 1:   Gamma(s) (1 - P(s, x)) with P's series,
//   otherwise:          Gamma(s, 2) by the fraction plus the integral from x
//                       to 2 of t^(s-1) e^-t, in u = ln t with 10-point
//                       Gauss–Legendre panels (width <= 2 and <= 4/|s|),
//                       summed in log space (no cancellation: both positive).
double log_upper_gamma(double s, double x) {
  if (!(x > 0.0) || !std::isfinite(s) || !std::isfinite(x)) return kNaN;
  auto continued_fraction = [](double s, double x) {
    constexpr double tiny = 1e-300, eps = 1e-16;
    double b = x + 1.0 - s, c = 1.0 / tiny, d = 1.0 / b, h = d;
    for (int i = 1; i < 100000; ++i) {
      const double an = -i * (i - s);
      b += 2.0;
      d = an * d + b;
      if (std::abs(d) < tiny) d = tiny;
      c = b + an / c;
      if (std::abs(c) < tiny) c = tiny;
      d = 1.0 / d;
      const double del = d * c;
      h *= del;
      if (std::abs(del - 1.0) < eps) break;
    }
    return -x + s * std::log(x) + std::log(h);
  };
  if (x >= std::max(2.0, s + 1.0)) return continued_fraction(s, x);
  // x < 1/2, s <= 1 away from the poles of Gamma(s): Gamma(s) - gamma(s, x) with
  // gamma(s, x) = x^s sum_k (-x)^k / (k! (s + k)). For s < 0 the k = 0 term
  // -x^s/s > 0 dominates at small x, so nothing cancels except within ~1e-6
  // of a pole (handled by the quadrature below).
  if (x < 0.5 && s <= 1.0 && (s > 0.0 || std::abs(s - std::round(s)) > 1e-6)) {
    double sum = 0.0, term = 1.0;  // term = (-x)^k / k!
    for (int k = 0; k < 200; ++k) {
      const double add = term / (s + k);
      sum += add;
      if (std::abs(add) < 1e-17 * std::abs(sum)) break;
      term *= -x / (k + 1);
    }
    const double value = std::tgamma(s) - std::exp(s * std::log(x)) * sum;
    if (value > 0.0 && std::isfinite(value)) return std::log(value);
  }
  if (s > 1.0) {
    double sum = 1.0 / s, term = sum;
    for (int n = 1; n < 100000; ++n) {
      term *= x / (s + n);
      sum += term;
      if (term < sum * 1e-17) break;
    }
    const double log_p = -x + s * std::log(x) + std::log(sum) - std::lgamma(s);
    return std::lgamma(s) + std::log1p(-std::exp(log_p));
  }
  static constexpr std::array<double, 5> node = {0.1488743389816312, 0.4333953941292472, 0.6794095682990244,
                                                 0.8650633666889845, 0.9739065285171717};
  static constexpr std::array<double, 5> weight = {0.2955242247147529, 0.2692667193099963, 0.2190863625159820,
                                                   0.1494513491505806, 0.0666713443086881};
  const double u0 = std::log(x), u1 = std::log(2.0);
  // 10-point Gauss–Legendre on a panel of width w integrates exp(s u - e^u)
  // (e^u <= 2) with relative error ~1e-24 ((|s| + 2) w / 2)^20: w <= 2 and
  // w <= 4 / |s| keep it below 1e-12.
  const double width = std::min(2.0, s != 0.0 ? 4.0 / std::abs(s) : 2.0);
  const auto panels = static_cast<int>(std::ceil((u1 - u0) / width));
  const double hw = 0.5 * (u1 - u0) / panels;
  double m = continued_fraction(s, 2.0), acc = 1.0;  // running log-sum-exp: exp(m) * acc
  auto add = [&](double log_term) {
    if (log_term > m) {
      acc = acc * std::exp(m - log_term) + 1.0;
      m = log_term;
    } else {
      acc += std::exp(log_term - m);
    }
  };
  std::array<double, 5> log_w;
  for (std::size_t k = 0; k < node.size(); ++k) log_w[k] = std::log(weight[k] * hw);
  for (int p = 0; p < panels; ++p) {
    const double c = u0 + (2 * p + 1) * hw;
    for (std::size_t k = 0; k < node.size(); ++k)
      for (double sign : {-1.0, 1.0}) {
        const double u = c + sign * hw * node[k];
        add(log_w[k] + s * u - std::exp(u));
      }
  }
  return m + std::log(acc);
}

namespace {

struct TailData {
  double log_l = 0.0;  // ln x_min
  double n = 0.0;      // all tail samples
  double n_obs = 0.0;
  double s1 = 0.0, s2 = 0.0, sy = 0.0;  // observed: sum ln y, sum ln^2 y, sum y
  std::vector<double> cens_y;           // censored y
  std::vector<double> y;                // every tail sample (pointwise terms)
  std::vector<std::uint8_t> cens;
  std::vector<std::uint32_t> group;
  std::size_t n_groups = 0;
};

// ln erfcx(x) = x^2 + ln erfc(x), without the cancellation for large x
// (Laplace's continued fraction erfc x = e^-x^2 / sqrt(pi) / (x + (1/2)/(x + 1/(x + (3/2)/(x + ...))))).
double log_erfcx(double x) {
  if (x < 5.0) return x * x + gsl_sf_log_erfc(x);
  double f = x;
  for (int k = 60; k >= 1; --k) f = x + 0.5 * k / f;
  return -std::log(f) - 0.5 * std::log(M_PI);
}

// The lognormal above y = 1 in t = ln y >= 0 is a normal truncated to t >= 0;
// in natural parameters (b, c) = (mu / sigma^2, 1 / (2 sigma^2)):
//   ln p(y) = (b - 1) t - c t^2 - ln Z(b, c),   Z = int_0^inf e^(b t - c t^2) dt
//   ln Z = (1/2) ln(pi / 4c) + ln erfcx(-b / (2 sqrt c)).
// The power law is the limit c -> 0 at finite b (ln Z -> -ln(-b)): a
// lognormal imitating a power law (mu -> -inf, sigma -> inf) stays at finite
// parameters, and the fit stops instead of creeping along that valley.
double log_z_truncated_normal(double b, double c) {
  return 0.5 * std::log(M_PI / (4.0 * c)) + log_erfcx(-b / (2.0 * std::sqrt(c)));
}
// ln of int_t^inf e^(b s - c s^2) ds = e^(b t - c t^2) Z(b - 2 c t, c).
double log_tail_truncated_normal(double b, double c, double t) {
  return b * t - c * t * t + log_z_truncated_normal(b - 2.0 * c * t, c);
}

// Mean negative log-likelihoods (without the common -ln L) in fit parameters.
struct ExpNll {  // p[0] = ln l
  const TailData* d;
  bool operator()(const double* p, double* cost) const {
    const double l = std::exp(p[0]);
    double sum_cy = 0.0;
    for (double y : d->cens_y) sum_cy += y - 1.0;
    *cost = -(d->n_obs * p[0] - l * (d->sy - d->n_obs) - l * sum_cy) / d->n;
    return std::isfinite(*cost);
  }
};

struct LognormalNll {  // p = (b, ln c)
  const TailData* d;
  bool operator()(const double* p, double* cost) const {
    const double b = p[0], c = std::exp(p[1]);
    const double lz = log_z_truncated_normal(b, c);
    double ll = (b - 1.0) * d->s1 - c * d->s2 - d->n_obs * lz;
    for (double y : d->cens_y) ll += log_tail_truncated_normal(b, c, std::log(y)) - lz;
    *cost = -ll / d->n;
    return std::isfinite(*cost);
  }
};

struct TruncatedNll {  // p = (a, ln B)
  const TailData* d;
  bool operator()(const double* p, double* cost) const {
    const double a = p[0], lb = p[1], B = std::exp(lb);
    const double lg1 = log_upper_gamma(1.0 - a, B);
    const double log_z = (a - 1.0) * lb + lg1;
    double ll = -a * d->s1 - B * d->sy - d->n_obs * log_z;
    for (double y : d->cens_y) ll += log_upper_gamma(1.0 - a, B * y) - lg1;
    *cost = -ll / d->n;
    return std::isfinite(*cost);
  }
};

// Pointwise log-likelihoods (with -ln L for observed samples).
// Pointwise log-likelihoods (with -ln L for observed samples), in the fit's
// parameters: exponential (ln l), lognormal (b, ln c), truncated (a, ln B).
void pointwise(Alternative m, const std::vector<double>& p, const TailData& d, std::vector<double>& out) {
  out.resize(d.y.size());
  switch (m) {
    case Alternative::exponential: {
      const double l = std::exp(p[0]), ll = p[0] - d.log_l;
      for (std::size_t i = 0; i < d.y.size(); ++i) out[i] = (d.cens[i] ? 0.0 : ll) - l * (d.y[i] - 1.0);
      break;
    }
    case Alternative::lognormal: {
      const double b = p[0], c = std::exp(p[1]), lz = log_z_truncated_normal(b, c);
      for (std::size_t i = 0; i < d.y.size(); ++i) {
        const double t = std::log(d.y[i]);
        out[i] = d.cens[i] ? log_tail_truncated_normal(b, c, t) - lz : (b - 1.0) * t - c * t * t - lz - d.log_l;
      }
      break;
    }
    case Alternative::truncated_power_law: {
      const double a = p[0], B = std::exp(p[1]);
      const double lg1 = log_upper_gamma(1.0 - a, B), log_z = (a - 1.0) * p[1] + lg1;
      for (std::size_t i = 0; i < d.y.size(); ++i) {
        const double y = d.y[i];
        out[i] = d.cens[i] ? log_upper_gamma(1.0 - a, B * y) - lg1 : -a * std::log(y) - B * y - log_z - d.log_l;
      }
      break;
    }
  }
}

void power_law_pointwise(double a, const TailData& d, std::vector<double>& out) {
  out.resize(d.y.size());
  for (std::size_t i = 0; i < d.y.size(); ++i) {
    const double ly = std::log(d.y[i]);
    out[i] = d.cens[i] ? -(a - 1.0) * ly : std::log(a - 1.0) - a * ly - d.log_l;
  }
}

}  // namespace

PowerLawComparison compare_power_law(const Samples& samples, const PowerLawFit& fit, const CompareOptions& options) {
  options.validate();
  PowerLawComparison out;
  if (!fit.converged || !std::isfinite(fit.alpha_density.value)) {
    out.message = "the power-law fit did not converge: " + fit.message;
    return out;
  }
  const std::size_t n = samples.values.size();
  if ((!samples.censored.empty() && samples.censored.size() != n) ||
      (!samples.groups.empty() && samples.groups.size() != n))
    throw std::invalid_argument("compare_power_law: censored/groups must be empty or match values");
  const double L = fit.x_min.value, a = fit.alpha_density.value;
  out.x_min = L;

  TailData d;
  d.log_l = std::log(L);
  std::unordered_map<std::uint64_t, std::uint32_t> gid;
  for (std::size_t i = 0; i < n; ++i) {
    const double x = samples.values[i];
    if (!(x >= L) || !std::isfinite(x)) continue;
    const double y = x / L;
    const bool c = !samples.censored.empty() && samples.censored[i];
    d.y.push_back(y);
    d.cens.push_back(c);
    if (!samples.groups.empty()) {
      auto [it, ins] = gid.try_emplace(samples.groups[i], static_cast<std::uint32_t>(gid.size()));
      d.group.push_back(it->second);
    }
    if (c) {
      d.cens_y.push_back(y);
    } else {
      const double ly = std::log(y);
      d.n_obs += 1.0;
      d.s1 += ly;
      d.s2 += ly * ly;
      d.sy += y;
    }
  }
  d.n = static_cast<double>(d.y.size());
  d.n_groups = gid.size();
  out.n_tail = d.y.size();
  if (d.n_obs < 2) {
    out.message = "fewer than two uncensored samples above x_min";
    return out;
  }
  const bool grouped = d.n_groups > 1;
  out.sigma_method =
      grouped ? "cluster-robust over " + std::to_string(d.n_groups) + " groups" : "iid (pointwise differences)";

  std::vector<double> l_pl, l_alt;
  power_law_pointwise(a, d, l_pl);
  const double ll_pl = std::accumulate(l_pl.begin(), l_pl.end(), 0.0);
  const double mean_ly = d.s1 / d.n_obs;
  const double var_ly = std::max(1e-6, d.s2 / d.n_obs - mean_ly * mean_ly);

  out.converged = true;
  for (Alternative alt : {Alternative::lognormal, Alternative::exponential, Alternative::truncated_power_law}) {
    AlternativeFit af;
    af.model = alt;
    detail::MinimiseResult m;
    switch (alt) {
      case Alternative::exponential: {
        double sum_all = d.sy - d.n_obs;
        for (double y : d.cens_y) sum_all += y - 1.0;
        m = detail::minimise_numeric<1>(ExpNll{&d}, {std::log(d.n_obs / sum_all)}, options.solver);
        af.parameter_names = {"lambda"};
        af.parameters = {std::exp(m.x[0]) / L};
        break;
      }
      case Alternative::lognormal: {
        // Seed: the untruncated moments of ln y.
        m = detail::minimise_numeric<2>(LognormalNll{&d}, {mean_ly / var_ly, std::log(0.5 / var_ly)}, options.solver);
        const double c = std::exp(m.x[1]), sigma2 = 0.5 / c;
        af.parameter_names = {"mu", "sigma"};
        af.parameters = {m.x[0] * sigma2 + d.log_l, std::sqrt(sigma2)};
        break;
      }
      case Alternative::truncated_power_law: {
        // Several seeds of the cut-off scale; keep the best converged minimum.
        const double y_mean = (d.sy + std::accumulate(d.cens_y.begin(), d.cens_y.end(), 0.0)) / d.n;
        for (double f : {1e-3, 1e-1, 1.0}) {
          auto mi = detail::minimise_numeric<2>(TruncatedNll{&d}, {a, std::log(f / y_mean)}, options.solver);
          if (m.x.empty() || (mi.converged && (!m.converged || mi.cost < m.cost))) m = mi;
        }
        af.parameter_names = {"alpha", "lambda"};
        af.parameters = {m.x[0], std::exp(m.x[1]) / L};
        break;
      }
    }
    af.iterations = m.iterations;
    af.converged = m.converged;
    af.message = m.message;
    pointwise(alt, m.x, d, l_alt);
    af.log_likelihood = std::accumulate(l_alt.begin(), l_alt.end(), 0.0);
    af.R = ll_pl - af.log_likelihood;
    // Variance of R.
    double var_r = 0.0;
    const double mean_d = af.R / d.n;
    if (grouped) {
      std::vector<double> rg(d.n_groups, 0.0), ng(d.n_groups, 0.0);
      for (std::size_t i = 0; i < d.y.size(); ++i) {
        rg[d.group[i]] += l_pl[i] - l_alt[i];
        ng[d.group[i]] += 1.0;
      }
      for (std::size_t g = 0; g < d.n_groups; ++g) var_r += std::pow(rg[g] - ng[g] * mean_d, 2);
    } else {
      for (std::size_t i = 0; i < d.y.size(); ++i) var_r += std::pow(l_pl[i] - l_alt[i] - mean_d, 2);
    }
    af.normalised_R = var_r > 0.0 ? af.R / std::sqrt(var_r) : 0.0;
    af.p_value = std::erfc(std::abs(af.normalised_R) / std::sqrt(2.0));
    if (alt == Alternative::truncated_power_law) af.p_nested = af.R < 0.0 ? 0.5 * std::erfc(std::sqrt(-af.R)) : 0.5;
    // The nested truncated law can only tie or beat the power law: it wins
    // when the nested test rejects lambda = 0. Otherwise the sign of R decides
    // when Vuong's p says it is significant.
    if (alt == Alternative::truncated_power_law)
      af.verdict = af.R < 0.0 && af.p_nested < options.p_threshold ? "alternative" : "inconclusive";
    else
      af.verdict = af.p_value < options.p_threshold ? (af.R > 0.0 ? "power law" : "alternative") : "inconclusive";
    if (!af.converged) {
      out.converged = false;
      if (out.message.empty()) out.message = std::string(name(alt)) + ": " + af.message;
    }
    out.alternatives.push_back(std::move(af));
  }
  return out;
}

std::string PowerLawComparison::report() const {
  std::ostringstream os;
  os << "likelihood ratios above x_min = " << fmt(x_min) << " (" << n_tail << " samples, sigma_R " << sigma_method
     << "); R > 0 favours the power law\n";
  for (const auto& a : alternatives) {
    os << "  vs " << name(a.model) << ": R = " << fmt(a.R) << ", R/sigma = " << fmt(a.normalised_R)
       << ", p = " << fmt(a.p_value);
    if (std::isfinite(a.p_nested)) os << ", nested p = " << fmt(a.p_nested);
    os << " -> " << a.verdict << " (";
    for (std::size_t k = 0; k < a.parameters.size(); ++k)
      os << (k ? ", " : "") << a.parameter_names[k] << " = " << fmt(a.parameters[k]);
    os << "; " << a.iterations << " iterations)" << (a.converged ? "" : " NOT converged: " + a.message) << "\n";
  }
  return os.str();
}

}  // namespace granular::fit
