// granular_histogram_bench — what binning a free time costs (Google Benchmark;
// docs/performance.md, "Estimators": the histograms and Boost.Histogram).
//
// Every case bins the same 4096 free-time-like values (log-uniform over
// 1e-7 .. 1e4, so a few fall outside the default 1e-6 .. 1e3 range) into
// free-times' default bins (20 per decade over 1e-6 .. 1e3, 180 bins):
//   log_guess        the former free-times code: one std::log for a first
//                    guess, then comparisons with the exact edges;
//   log_axis         LogAxis (estimators/src/log_axis.hpp): exponent bits and a
//                    table, then at most a comparison or two (same bins);
//   boost_variable   boost::histogram::axis::variable over the same edges (a
//                    binary search; the reference the tests compare with);
//   boost_regular_log  boost::histogram::axis::regular with transform::log
//                    (one std::log; its edges are exp(log lo + i delta), not
//                    the same bits as free-times' edges);
// and filling: the index plus one += into a plain array of doubles (what a
// window's sums are) against boost::histogram with weight_storage (sum of
// weights and of squared weights per bin) and with the default storage.
//
//   granular_histogram_bench [--benchmark_filter=REGEX] [--benchmark_repetitions=N]
#include <benchmark/benchmark.h>

#include <boost/histogram.hpp>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "../src/log_axis.hpp"

namespace {

namespace bh = boost::histogram;
using granular::estimators::detail::LogAxis;

constexpr double kLo = 1e-6, kHi = 1e3;
constexpr int kBinsPerDecade = 20;

std::vector<double> edges() {
  const int nb = static_cast<int>(std::ceil(kBinsPerDecade * std::log10(kHi / kLo) - 1e-9));
  std::vector<double> e(std::size_t(nb) + 1);
  for (int i = 0; i <= nb; ++i) e[std::size_t(i)] = kLo * std::pow(kHi / kLo, double(i) / nb);
  e.front() = kLo;
  e.back() = kHi;
  return e;
}

const std::vector<double>& values() {
  static const std::vector<double> v = [] {
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> u(std::log(1e-7), std::log(1e4));
    std::vector<double> x(4096);
    for (double& y : x) y = std::exp(u(rng));
    return x;
  }();
  return v;
}

// The former free-times binning (a log for the guess, exact comparisons after).
int log_guess(const std::vector<double>& e, double log_lo, double inv_log_span, double x) {
  const int nb = int(e.size()) - 1;
  if (!(x >= e.front())) return -1;
  if (x >= e.back()) return nb;
  int b = std::clamp(static_cast<int>((std::log(x) - log_lo) * inv_log_span * nb), 0, nb - 1);
  while (b > 0 && x < e[std::size_t(b)]) --b;
  while (b < nb - 1 && x >= e[std::size_t(b) + 1]) ++b;
  return b;
}

void BM_log_guess(benchmark::State& st) {
  const std::vector<double> e = edges();
  const double lo = std::log(kLo), inv = 1.0 / std::log(kHi / kLo);
  for (auto _ : st) {
    int s = 0;
    for (double x : values()) s += log_guess(e, lo, inv, x);
    benchmark::DoNotOptimize(s);
  }
  st.SetItemsProcessed(st.iterations() * std::int64_t(values().size()));
}

void BM_log_axis(benchmark::State& st) {
  const LogAxis ax(edges());
  for (auto _ : st) {
    int s = 0;
    for (double x : values()) s += ax.index(x);
    benchmark::DoNotOptimize(s);
  }
  st.SetItemsProcessed(st.iterations() * std::int64_t(values().size()));
}

void BM_boost_variable(benchmark::State& st) {
  const std::vector<double> e = edges();
  const bh::axis::variable<> ax(e.begin(), e.end());
  for (auto _ : st) {
    int s = 0;
    for (double x : values()) s += ax.index(x);
    benchmark::DoNotOptimize(s);
  }
  st.SetItemsProcessed(st.iterations() * std::int64_t(values().size()));
}

void BM_boost_regular_log(benchmark::State& st) {
  const bh::axis::regular<double, bh::axis::transform::log> ax(static_cast<unsigned>(edges().size() - 1), kLo, kHi);
  for (auto _ : st) {
    int s = 0;
    for (double x : values()) s += ax.index(x);
    benchmark::DoNotOptimize(s);
  }
  st.SetItemsProcessed(st.iterations() * std::int64_t(values().size()));
}

void BM_fill_array_log_axis(benchmark::State& st) {
  const LogAxis ax(edges());
  std::vector<double> counts(std::size_t(ax.size()) + 2, 0.0);
  for (auto _ : st) {
    for (double x : values()) counts[std::size_t(ax.index(x) + 1)] += 1.0;
    benchmark::DoNotOptimize(counts.data());
  }
  st.SetItemsProcessed(st.iterations() * std::int64_t(values().size()));
}

void BM_fill_boost_weight_log_axis(benchmark::State& st) {
  auto h = bh::make_histogram_with(bh::weight_storage(), LogAxis(edges()));
  for (auto _ : st) {
    for (double x : values()) h(x, bh::weight(1.0));
    benchmark::DoNotOptimize(h.at(0));
  }
  st.SetItemsProcessed(st.iterations() * std::int64_t(values().size()));
}

void BM_fill_boost_default_log_axis(benchmark::State& st) {
  auto h = bh::make_histogram(LogAxis(edges()));
  for (auto _ : st) {
    for (double x : values()) h(x);
    benchmark::DoNotOptimize(h.at(0));
  }
  st.SetItemsProcessed(st.iterations() * std::int64_t(values().size()));
}

void BM_fill_boost_weight_regular_log(benchmark::State& st) {
  auto h = bh::make_histogram_with(bh::weight_storage(), bh::axis::regular<double, bh::axis::transform::log>(
                                                             static_cast<unsigned>(edges().size() - 1), kLo, kHi));
  for (auto _ : st) {
    for (double x : values()) h(x, bh::weight(1.0));
    benchmark::DoNotOptimize(h.at(0));
  }
  st.SetItemsProcessed(st.iterations() * std::int64_t(values().size()));
}

BENCHMARK(BM_log_guess);
BENCHMARK(BM_log_axis);
BENCHMARK(BM_boost_variable);
BENCHMARK(BM_boost_regular_log);
BENCHMARK(BM_fill_array_log_axis);
BENCHMARK(BM_fill_boost_weight_log_axis);
BENCHMARK(BM_fill_boost_default_log_axis);
BENCHMARK(BM_fill_boost_weight_regular_log);

}  // namespace

BENCHMARK_MAIN();
