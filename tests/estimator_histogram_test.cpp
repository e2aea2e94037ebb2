// LogAxis (estimators/src/log_axis.hpp), the free-times histograms' bins:
// its index must be exactly the bin of Boost.Histogram's variable axis over
// the same edges (the reference: std::upper_bound on the edges, independent
// of LogAxis's table), for values on, next to and between the edges, and it
// must work as an axis of a boost::histogram (fill, +=).
// CentredAxis and VelocitySums (estimators/src/bins.hpp), the
// correlation strip's bins: bin k holds [(k - 1/2) w, (k + 1/2) w) (the
// reference: Boost's regular axis over the same bins, away from the edges
// where the two roundings may differ), values outside are dropped, and the
// per-bin raw sums are the sums over the grains filled (`+=` adds them).
// LagAxis and LagSums (bins.hpp), diffusion's lags: lag k in bin k, values
// outside 0 .. lags - 1 dropped, each cell the nine sums of the tracers
// filled at its lag (pair fields only for paired ones), `+=` adds them.
#include <gtest/gtest.h>

#include <boost/histogram.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <random>
#include <type_traits>
#include <utility>
#include <vector>

#include "../estimators/src/log_axis.hpp"
#include "../estimators/src/bins.hpp"

namespace {

using granular::estimators::detail::CentredAxis;
using granular::estimators::detail::LagAxis;
using granular::estimators::detail::LagHistogram;
using granular::estimators::detail::LagSums;
using granular::estimators::detail::LogAxis;
using granular::estimators::detail::StripHistogram;
using granular::estimators::detail::VelocitySums;
namespace bh = boost::histogram;

// The edges free-times uses: nb = ceil(bpd log10(hi/lo)) bins, e_i = lo (hi/lo)^(i/nb).
std::vector<double> log_edges(double lo, double hi, int bpd) {
  const int nb = std::max(1, static_cast<int>(std::ceil(bpd * std::log10(hi / lo) - 1e-9)));
  std::vector<double> e(std::size_t(nb) + 1);
  for (int i = 0; i <= nb; ++i) e[std::size_t(i)] = lo * std::pow(hi / lo, double(i) / nb);
  e.front() = lo;
  e.back() = hi;
  return e;
}

void expect_same_bins(const std::vector<double>& edges) {
  const LogAxis ax(edges);
  const bh::axis::variable<double, bh::use_default, bh::axis::option::bitset<3>> ref(edges.begin(), edges.end());
  ASSERT_EQ(ax.size(), ref.size());
  std::vector<double> xs;
  for (double e : edges) {
    xs.push_back(e);
    xs.push_back(std::nextafter(e, 0.0));
    xs.push_back(std::nextafter(e, std::numeric_limits<double>::infinity()));
  }
  std::mt19937_64 rng(12345);
  std::uniform_real_distribution<double> u(std::log(edges.front()) - 1.0, std::log(edges.back()) + 1.0);
  for (int k = 0; k < 200000; ++k) xs.push_back(std::exp(u(rng)));
  for (double x : {0.0, -1.0, 1e-300, 1e300, std::numeric_limits<double>::infinity()}) xs.push_back(x);
  int bad = 0;
  for (double x : xs) {
    if (ax.index(x) != ref.index(x) && ++bad < 5)
      ADD_FAILURE() << "x = " << x << ": " << ax.index(x) << " vs " << ref.index(x);
  }
  EXPECT_EQ(bad, 0);
  EXPECT_EQ(ax.index(std::numeric_limits<double>::quiet_NaN()), -1);  // NaN counts as underflow
  for (int i = 0; i <= ax.size(); ++i) EXPECT_EQ(ax.value(i), edges[std::size_t(i)]);
}

TEST(LogAxis, SameBinsAsBoostVariableAxis) {
  expect_same_bins(log_edges(1e-6, 1e3, 20));  // free-times' default tau_range and path_range
  expect_same_bins(log_edges(1e-6, 1e3, 1));
  expect_same_bins(log_edges(0.3, 7.0, 7));
  expect_same_bins(log_edges(1e-3, 1e-2, 10000));         // bins far narrower than a table slot
  expect_same_bins({1.0, 1.5, 100.0, 100.0000001, 1e8});  // unequal bins
}

TEST(LogAxis, RefusesBadEdges) {
  EXPECT_THROW(LogAxis({1.0}), std::invalid_argument);
  EXPECT_THROW(LogAxis({0.0, 1.0}), std::invalid_argument);
  EXPECT_THROW(LogAxis({1.0, 1.0}), std::invalid_argument);
  EXPECT_THROW(LogAxis({1.0, std::numeric_limits<double>::infinity()}), std::invalid_argument);
}

TEST(LogAxis, IsABoostHistogramAxis) {
  const std::vector<double> edges = log_edges(1e-2, 1e2, 5);
  auto a = bh::make_histogram_with(bh::weight_storage(), LogAxis(edges));
  auto b = a;
  const std::vector<double> xs{1e-3, 0.01, 0.02, 1.0, 1.0, 50.0, 1e2, 1e3};
  for (double x : xs) a(x, bh::weight(2.0));
  b(1.0);
  b += a;
  const LogAxis ax(edges);
  // Expected per bin from the reference axis (underflow -1, overflow size()).
  const bh::axis::variable<> ref(edges.begin(), edges.end());
  std::vector<double> want(std::size_t(ax.size()) + 2, 0.0);
  for (double x : xs) want[std::size_t(ref.index(x) + 1)] += 2.0;
  want[std::size_t(ref.index(1.0) + 1)] += 1.0;
  for (int i = -1; i <= ax.size(); ++i) EXPECT_EQ(static_cast<double>(b.at(i).value()), want[std::size_t(i + 1)]) << i;
}

TEST(CentredAxis, BinsCentredOnMultiplesOfTheWidth) {
  const double w = 2.0;
  const int k_min = -12, k_max = 12, nb = k_max - k_min + 1;
  const CentredAxis ax(1.0 / w, k_min, nb);
  ASSERT_EQ(ax.size(), nb);
  const bh::axis::regular<double, bh::use_default, bh::use_default, bh::axis::option::bitset<3>> ref(
      unsigned(nb), (k_min - 0.5) * w, (k_max + 0.5) * w);
  std::mt19937_64 gen(7);
  std::uniform_real_distribution<double> u(-40.0, 40.0);
  int inside = 0;
  for (int n = 0; n < 100000; ++n) {
    const double x = u(gen);
    const double f = x / w + 0.5;
    if (std::abs(f - std::round(f)) < 1e-9) continue;  // at an edge: the roundings may differ
    const int r = ref.index(x);
    EXPECT_EQ(ax.index(x), r) << x;
    inside += (r >= 0 && r < nb);
  }
  EXPECT_GT(inside, 50000);
  EXPECT_EQ(ax.index(0.0), -k_min);      // the reference bin k = 0 is centred on 0
  EXPECT_EQ(ax.index(-1.0), -k_min);     // its lower edge -w/2 belongs to it
  EXPECT_EQ(ax.index(1.0), -k_min + 1);  // its upper edge to the next bin
  EXPECT_EQ(ax.index(-1e9), -1);
  EXPECT_EQ(ax.index(1e9), nb);
}

TEST(CentredAxis, StripHistogramKeepsRawSumsAndAdds) {
  const int k_min = -3, nb = 7;  // bins k = -3 .. 3 of width 1
  auto h = bh::make_histogram_with(bh::dense_storage<VelocitySums>(), CentredAxis(1.0, k_min, nb));
  auto half = h;
  std::mt19937_64 gen(11);
  std::uniform_real_distribution<double> ux(-5.0, 5.0), uv(-1.0, 1.0);
  std::vector<VelocitySums> want(static_cast<std::size_t>(nb));
  int dropped = 0;
  for (int n = 0; n < 2000; ++n) {
    const double x = ux(gen), vx = uv(gen), vy = uv(gen);
    h(x, bh::sample(vx, vy));
    if (n % 2 == 0) half(x, bh::sample(vx, vy));
    const int b = static_cast<int>(std::floor(x + 0.5)) - k_min;
    if (b < 0 || b >= nb) {
      ++dropped;
      continue;
    }
    VelocitySums& s = want[std::size_t(b)];  // the same additions in the same order
    s.n += 1.0, s.sx += vx, s.sy += vy, s.sxx += vx * vx, s.syy += vy * vy;
  }
  EXPECT_GT(dropped, 0);
  double total = 0.0;
  for (int b = 0; b < nb; ++b) {
    EXPECT_EQ(h.at(b), want[std::size_t(b)]) << b;
    total += h.at(b).n;
  }
  EXPECT_EQ(total, 2000.0 - dropped);
  // += adds bin by bin (the other half filled separately).
  auto other = bh::make_histogram_with(bh::dense_storage<VelocitySums>(), CentredAxis(1.0, k_min, nb));
  gen.seed(11);
  for (int n = 0; n < 2000; ++n) {
    const double x = ux(gen), vx = uv(gen), vy = uv(gen);
    if (n % 2 == 1) other(x, bh::sample(vx, vy));
  }
  half += other;
  for (int b = 0; b < nb; ++b) {
    const VelocitySums &a = half.at(b), &c = h.at(b);
    EXPECT_EQ(a.n, c.n) << b;
    for (auto [p, q] : {std::pair{a.sx, c.sx}, {a.sy, c.sy}, {a.sxx, c.sxx}, {a.syy, c.syy}}) {
      EXPECT_NEAR(p, q, 1e-12 * std::max(1.0, std::abs(q))) << b;  // two partial sums: rounding only
    }
  }
  h.reset();
  for (int b = 0; b < nb; ++b) EXPECT_EQ(h.at(b), VelocitySums{}) << b;
  static_assert(std::is_same_v<decltype(h), StripHistogram>);
}

TEST(LagAxis, LagHistogramKeepsTheNineSumsPerLag) {
  const int lags = 6;
  auto h = bh::make_histogram_with(bh::dense_storage<LagSums>(), LagAxis(0, lags));
  static_assert(std::is_same_v<decltype(h), LagHistogram>);
  EXPECT_EQ(h.axis().size(), lags);
  auto even = h, odd = h;
  std::mt19937_64 gen(12);
  std::uniform_int_distribution<int> ulag(-1, lags);  // -1 and lags: outside, dropped
  std::uniform_real_distribution<double> u(-3.0, 3.0);
  std::vector<LagSums> want(static_cast<std::size_t>(lags)), mag(want);
  int dropped = 0;
  for (int n = 0; n < 3000; ++n) {
    const int k = ulag(gen);
    const double dx = u(gen), dy = u(gen), px = u(gen), d = std::abs(u(gen)), d0 = std::abs(u(gen));
    const bool paired = n % 3 != 0, nearest = n % 5 < 3;
    const auto fill = [&](LagHistogram& g) { g(k, bh::sample(dx, dy, paired, px, d, d0, nearest)); };
    fill(h);
    fill(n % 2 == 0 ? even : odd);
    if (k < 0 || k >= lags) {
      ++dropped;
      continue;
    }
    std::array<double, 9>& s = want[std::size_t(k)].s;  // the same additions in the same order
    s[0] += 1.0, s[1] += std::abs(dx), s[2] += dx * dx, s[3] += dy;
    if (paired) s[4] += 1.0, s[5] += std::abs(px), s[6] += d, s[7] += d - d0, s[8] += nearest ? 1.0 : 0.0;
    std::array<double, 9>& m = mag[std::size_t(k)].s;  // sum of |term| per field, for the rounding bound
    m[3] += std::abs(dy);
    if (paired) m[7] += std::abs(d - d0);
  }
  EXPECT_GT(dropped, 0);
  double total = 0.0;
  for (int k = 0; k < lags; ++k) {
    EXPECT_EQ(h.at(k), want[std::size_t(k)]) << k;
    total += h.at(k).s[0];
  }
  EXPECT_EQ(total, 3000.0 - dropped);
  // += of two partial sums per lag: counts exact; a sum of n terms in another
  // order within 2 n eps sum |term| (each order within (n - 1) eps sum |term|
  // of the exact sum; fields of non-negative terms: sum |term| = the sum).
  even += odd;
  for (int k = 0; k < lags; ++k) {
    const LagSums &a = even.at(k), &c = h.at(k);
    for (std::size_t f : {0u, 4u, 8u}) EXPECT_EQ(a.s[f], c.s[f]) << k << " " << f;
    for (std::size_t f : {1u, 2u, 3u, 5u, 6u, 7u}) {
      const double n = f < 4 ? c.s[0] : c.s[4], abs_sum = (f == 3 || f == 7) ? mag[std::size_t(k)].s[f] : c.s[f];
      EXPECT_NEAR(a.s[f], c.s[f], 2.0 * n * std::numeric_limits<double>::epsilon() * abs_sum) << k << " " << f;
    }
  }
}

}  // namespace
