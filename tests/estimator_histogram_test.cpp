// LogAxis (estimators/src/log_axis.hpp), the free-times histograms' bins:
// its index must be exactly the bin of Boost.Histogram's variable axis over
// the same edges (the reference: std::upper_bound on the edges, independent
// of LogAxis's table), for values on, next to and between the edges, and it
// must work as an axis of a boost::histogram (fill, +=).
#include <gtest/gtest.h>

#include <boost/histogram.hpp>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "../estimators/src/log_axis.hpp"

namespace {

using granular::estimators::detail::LogAxis;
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
    if (ax.index(x) != ref.index(x) && ++bad < 5) ADD_FAILURE() << "x = " << x << ": " << ax.index(x) << " vs " << ref.index(x);
  }
  EXPECT_EQ(bad, 0);
  EXPECT_EQ(ax.index(std::numeric_limits<double>::quiet_NaN()), -1);  // NaN counts as underflow
  for (int i = 0; i <= ax.size(); ++i) EXPECT_EQ(ax.value(i), edges[std::size_t(i)]);
}

TEST(LogAxis, SameBinsAsBoostVariableAxis) {
  expect_same_bins(log_edges(1e-6, 1e3, 20));  // free-times' default tau_range and path_range
  expect_same_bins(log_edges(1e-6, 1e3, 1));
  expect_same_bins(log_edges(0.3, 7.0, 7));
  expect_same_bins(log_edges(1e-3, 1e-2, 10000));  // bins far narrower than a table slot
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

}  // namespace
