// granular fits — KS scan of x_min with the closed-form exponent.
//
// Cost model (n samples, C candidates, K = ks_max_points): one sort; then per
// scan (data or bootstrap replicate) one forward pass for the Kaplan–Meier
// survival, one backward pass that records the tail sums at every candidate,
// and at most C * K evaluations of exp for the KS distances. A bootstrap
// replicate is a vector of integer multiplicities on the same sorted array,
// so it never re-sorts.
#include "tail.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>
#include <unordered_map>

#include "detail.hpp"

namespace granular::fit::detail {

Sorted sort_samples(const Samples& in, const std::string& where) {
  const std::size_t n = in.values.size();
  if (!in.censored.empty() && in.censored.size() != n)
    throw std::invalid_argument(where + ": censored has " + std::to_string(in.censored.size()) + " flags for " +
                                std::to_string(n) + " values");
  if (!in.groups.empty() && in.groups.size() != n)
    throw std::invalid_argument(where + ": groups has " + std::to_string(in.groups.size()) + " ids for " +
                                std::to_string(n) + " values");
  if (n >= std::size_t{1} << 32)
    throw std::invalid_argument(where + ": " + std::to_string(n) + " values: at most 2^32 - 1");
  for (std::size_t i = 0; i < n; ++i)
    if (!(in.values[i] > 0.0) || !std::isfinite(in.values[i]))
      throw std::invalid_argument(where + ": values[" + std::to_string(i) + "] = " + fmt(in.values[i]) +
                                  ": must be finite and > 0");

  // Dense group indices (first-appearance order: deterministic). Small ids
  // (the usual grain ids or block indices) use a table, others a hash map.
  std::vector<std::uint32_t> dense(n);
  std::size_t n_groups = n;
  if (in.groups.empty()) {
    std::iota(dense.begin(), dense.end(), 0u);
  } else {
    const std::uint64_t max_id = *std::max_element(in.groups.begin(), in.groups.end());
    std::uint32_t next = 0;
    if (max_id < std::max<std::uint64_t>(4 * n, 1024)) {
      constexpr std::uint32_t unset = 0xffffffffu;
      std::vector<std::uint32_t> table(max_id + 1, unset);
      for (std::size_t i = 0; i < n; ++i) {
        std::uint32_t& t = table[in.groups[i]];
        if (t == unset) t = next++;
        dense[i] = t;
      }
    } else {
      std::unordered_map<std::uint64_t, std::uint32_t> id;
      for (std::size_t i = 0; i < n; ++i) {
        auto [it, inserted] = id.try_emplace(in.groups[i], next);
        next += inserted;
        dense[i] = it->second;
      }
    }
    n_groups = next;
  }

  // Sort (value, censored, index) records: contiguous, so the sort streams.
  struct Key {
    double v;
    std::uint32_t i;
    std::uint32_t c;
  };
  std::vector<Key> key(n);
  for (std::size_t i = 0; i < n; ++i)
    key[i] = {in.values[i], static_cast<std::uint32_t>(i), in.censored.empty() ? 0u : (in.censored[i] ? 1u : 0u)};
  std::sort(key.begin(), key.end(), [](const Key& a, const Key& b) { return a.v < b.v || (a.v == b.v && a.c < b.c); });

  Sorted s;
  s.x.resize(n);
  s.lx.resize(n);
  s.cens.resize(n);
  s.group.resize(n);
  s.n_groups = n_groups;
  for (std::size_t j = 0; j < n; ++j) {
    const Key& k = key[j];
    s.x[j] = k.v;
    s.lx[j] = std::log(k.v);
    s.cens[j] = static_cast<std::uint8_t>(k.c);
    s.group[j] = dense[k.i];
    s.n_censored += k.c;
  }
  return s;
}

void draw_group_weights(const Sorted& s, std::mt19937_64& rng, Workspace& ws) {
  const std::size_t g = s.n_groups;
  ws.counts.assign(g, 0);
  for (std::size_t k = 0; k < g; ++k) ++ws.counts[bounded(rng, g)];
  ws.w.resize(s.size());
  for (std::size_t j = 0; j < s.size(); ++j) ws.w[j] = ws.counts[s.group[j]];
}

void survival_before(const Sorted& s, const std::uint32_t* w, std::vector<double>& surv) {
  const std::size_t n = s.size();
  surv.resize(n + 1);
  double total = 0.0;
  if (w) {
    for (std::size_t j = 0; j < n; ++j) total += w[j];
  } else {
    total = static_cast<double>(n);
  }
  double at_risk = total;  // weight at indices >= j: exact integers in double
  surv[0] = 1.0;
  if (s.n_censored == 0) {
    for (std::size_t j = 0; j < n; ++j) {
      at_risk -= w ? w[j] : 1.0;
      surv[j + 1] = at_risk / total;
    }
    return;
  }
  double km = 1.0;
  for (std::size_t j = 0; j < n; ++j) {
    const double wj = w ? w[j] : 1.0;
    if (!s.cens[j] && wj > 0.0 && at_risk > 0.0) km *= 1.0 - wj / at_risk;
    at_risk -= wj;
    surv[j + 1] = km;
  }
}

std::vector<std::size_t> candidate_starts(const Sorted& s, const XminOptions& o) {
  const std::size_t n = s.size();
  std::vector<std::size_t> out;
  if (n == 0) return out;
  if (std::isfinite(o.fixed)) {
    const auto it = std::lower_bound(s.x.begin(), s.x.end(), o.fixed);
    out.push_back(static_cast<std::size_t>(it - s.x.begin()));
    return out;
  }
  // Distinct uncensored values in [lo, hi] with enough uncensored tail.
  std::size_t n_obs = n - s.n_censored;
  std::vector<std::uint32_t> pos, tail;
  std::size_t obs_before = 0;
  for (std::size_t j = 0; j < n;) {
    std::size_t k = j;  // the run of equal values
    std::size_t obs_in_run = 0;
    while (k < n && s.x[k] == s.x[j]) obs_in_run += !s.cens[k++];
    const std::size_t obs_tail = n_obs - obs_before;
    if (obs_in_run > 0 && s.x[j] >= o.lo && s.x[j] <= o.hi && obs_tail >= o.min_tail) {
      pos.push_back(static_cast<std::uint32_t>(j));
      tail.push_back(static_cast<std::uint32_t>(obs_tail));
    }
    obs_before += obs_in_run;
    j = k;
  }
  const std::size_t m = pos.size();
  if (m <= o.max_candidates) {
    out.assign(pos.begin(), pos.end());
    return out;
  }
  // Half uniform in rank, half geometric in tail size.
  const std::size_t half = o.max_candidates / 2;
  std::vector<std::size_t> pick;
  for (std::size_t k = 0; k < half; ++k)
    pick.push_back(static_cast<std::size_t>(std::llround(static_cast<double>(k) * static_cast<double>(m - 1) /
                                                         static_cast<double>(half - 1 ? half - 1 : 1))));
  const double t_max = tail.front(), t_min = tail.back();
  const std::size_t rest = o.max_candidates - half;
  for (std::size_t k = 0; k < rest; ++k) {
    const double f = rest > 1 ? static_cast<double>(k) / static_cast<double>(rest - 1) : 0.0;
    const double target = t_max * std::pow(t_min / t_max, f);
    // tail is decreasing: the last entry with tail >= target.
    const auto it = std::partition_point(tail.begin(), tail.end(), [&](std::uint32_t t) { return t >= target; });
    const std::size_t idx = it == tail.begin() ? 0 : static_cast<std::size_t>(it - tail.begin()) - 1;
    pick.push_back(idx);
  }
  std::sort(pick.begin(), pick.end());
  pick.erase(std::unique(pick.begin(), pick.end()), pick.end());
  for (std::size_t k : pick) out.push_back(pos[k]);
  return out;
}

double ks_distance(const Sorted& s, const std::vector<double>& surv, std::size_t start, double log_x_min, double alpha,
                   std::size_t ks_max_points) {
  const std::size_t n = s.size();
  const double s0 = surv[start];
  if (!(s0 > 0.0)) return kInf;
  const std::size_t len = n - start;
  const std::size_t stride = ks_max_points == 0 || len <= ks_max_points ? 1 : (len + ks_max_points - 1) / ks_max_points;
  const double b = alpha - 1.0, l0 = log_x_min, inv = 1.0 / s0;
  double d = 0.0;
  auto at = [&](std::size_t j) {
    const double m = std::exp(-b * (s.lx[j] - l0));
    d = std::max(d, std::max(std::abs(surv[j] * inv - m), std::abs(surv[j + 1] * inv - m)));
  };
  std::size_t j = start;
  for (; j < n; j += stride) at(j);
  if (j - stride != n - 1) at(n - 1);
  return d;
}

ScanResult scan(const Sorted& s, const std::uint32_t* w, const std::vector<double>& surv,
                std::span<const std::size_t> starts, const XminOptions& o) {
  ScanResult r;
  const std::size_t n = s.size();
  if (starts.empty()) {
    r.message = "no x_min candidate: fewer than min_tail = " + std::to_string(o.min_tail) +
                " uncensored samples above every candidate in [" + fmt(o.lo) + ", " + fmt(o.hi) + "]";
    return r;
  }
  // One backward pass: the tail sums at every candidate.
  std::vector<Tail> tails(starts.size());
  double w_obs = 0.0, w_cens = 0.0, l_obs = 0.0, l_cens = 0.0;
  std::size_t k = starts.size();
  for (std::size_t j = n; j-- > starts.front();) {
    const double wj = w ? w[j] : 1.0;
    if (s.cens[j]) {
      w_cens += wj;
      l_cens += wj * s.lx[j];
    } else {
      w_obs += wj;
      l_obs += wj * s.lx[j];
    }
    while (k > 0 && starts[k - 1] == j) {
      --k;
      Tail& t = tails[k];
      t.start = j;
      t.x_min = s.x[j];
      t.w_obs = w_obs;
      t.w_cens = w_cens;
      t.sum_obs = l_obs - w_obs * s.lx[j];
      t.sum_cens = l_cens - w_cens * s.lx[j];
    }
  }
  // A fixed x_min above every sample: starts = {n}.
  for (std::size_t c = 0; c < starts.size(); ++c)
    if (starts[c] >= n) tails[c] = Tail{n, std::isfinite(o.fixed) ? o.fixed : kNaN, 0, 0, 0, 0};
  if (std::isfinite(o.fixed))
    for (auto& t : tails) {  // x_min need not be a sample: shift the sums
      if (t.start >= n) continue;
      const double d = s.lx[t.start] - std::log(o.fixed);
      t.sum_obs += t.w_obs * d;
      t.sum_cens += t.w_cens * d;
      t.x_min = o.fixed;
    }

  double best = kInf;
  for (const Tail& t : tails) {
    if (t.w_obs < static_cast<double>(std::max<std::size_t>(o.min_tail, 2))) continue;
    if (!(t.sum_obs + t.sum_cens > 0.0)) continue;
    ++r.admissible;
    const double a = t.alpha();
    const double d = ks_distance(s, surv, t.start, std::log(t.x_min), a, o.ks_max_points);
    if (d < best) {
      best = d;
      r.ok = true;
      r.tail = t;
      r.alpha = a;
      r.ks = d;
    }
  }
  if (!r.ok)
    r.message = "no x_min candidate has min_tail = " + std::to_string(o.min_tail) +
                " uncensored samples (with positive log-sum) in its tail";
  return r;
}

}  // namespace granular::fit::detail
