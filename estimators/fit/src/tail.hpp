// granular fits — the sorted-sample core of the continuous power-law fit:
// KS scan of x_min with the closed-form ML exponent, on the original sample
// or on a bootstrap replicate given as integer multiplicities (private).
#pragma once

#include <cstddef>
#include <cstdint>
#include <random>
#include <span>
#include <string>
#include <vector>

#include "granular/fit/powerlaw.hpp"

namespace granular::fit::detail {

// The samples sorted by value (observed before censored at equal values), with
// ln x, censoring flags and dense group indices carried along.
struct Sorted {
  std::vector<double> x;
  std::vector<double> lx;
  std::vector<std::uint8_t> cens;
  std::vector<std::uint32_t> group;
  std::size_t n_groups = 0;
  std::size_t n_censored = 0;
  std::size_t size() const { return x.size(); }
};

// Validates (throws std::invalid_argument) and sorts. `where` prefixes messages.
Sorted sort_samples(const Samples& s, const std::string& where);

// Per-replicate scratch space.
struct Workspace {
  std::vector<double> surv;           // size n + 1
  std::vector<std::uint32_t> w;       // size n (bootstrap multiplicities)
  std::vector<std::uint32_t> counts;  // size n_groups
};

// Multiplicities of one group bootstrap replicate: G groups drawn with
// replacement, every sample weighted by its group's draw count.
void draw_group_weights(const Sorted& s, std::mt19937_64& rng, Workspace& ws);

// surv[j] = Kaplan–Meier survival just before sorted index j (surv[0] = 1),
// weighted by w (nullptr: all ones). Without censoring it is exactly the
// fraction of weight at indices >= j.
void survival_before(const Sorted& s, const std::uint32_t* w, std::vector<double>& surv);

// Tail sufficient statistics at a start index (x_min = x[start]).
struct Tail {
  std::size_t start = 0;
  double x_min = 0.0;
  double w_obs = 0.0;     // weight of uncensored samples >= x_min
  double w_cens = 0.0;    // weight of censored samples >= x_min
  double sum_obs = 0.0;   // sum w ln(x / x_min) over uncensored
  double sum_cens = 0.0;  // sum w ln(c / x_min) over censored
  // The censored-likelihood ML exponent (closed form): a - 1 = w_obs / (sum_obs + sum_cens).
  double alpha() const { return 1.0 + w_obs / (sum_obs + sum_cens); }
};

// Candidate start indices (ascending) for the x_min scan.
std::vector<std::size_t> candidate_starts(const Sorted& s, const XminOptions& o);

// KS distance between the (weighted, Kaplan–Meier) empirical survival of the
// tail and (x / x_min)^-(a-1), evaluated at every stride-th index.
// The model is anchored at log_x_min (= lx[start] unless x_min is fixed
// between samples).
double ks_distance(const Sorted& s, const std::vector<double>& surv, std::size_t start, double log_x_min, double alpha,
                   std::size_t ks_max_points);

struct ScanResult {
  bool ok = false;
  Tail tail;
  double alpha = 0.0;
  double ks = 0.0;
  std::size_t admissible = 0;  // candidates with enough tail
  std::string message;
};

// Scans the candidates; `surv` must hold survival_before(s, w). The chosen
// candidate minimises the KS distance (ties: the smaller x_min).
ScanResult scan(const Sorted& s, const std::uint32_t* w, const std::vector<double>& surv,
                std::span<const std::size_t> starts, const XminOptions& o);

}  // namespace granular::fit::detail
