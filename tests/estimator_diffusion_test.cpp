// The diffusion estimator (docs/estimators.md, "diffusion"): tracers tagged
// when they pass below y0 near x0, their lateral displacement against the time
// since tagging, pairs that start as nearest neighbours, exit statistics.
// Synthetic samples built here (no engine) drive the estimator as an Observer
// on a chute Scene, so every expected value is known exactly:
//   - ballistic tracers, lateral speed u: <|dx|> = |u| t exactly;
//   - a random walk, Gaussian steps of variance 2 D dt per sample:
//     <dx^2> = 2 D t and <|dx|> = sqrt(4 D t / pi) (theory), slope 1/2 on
//     log-log, within the estimated error bars;
//   - the nearest-neighbour pair rule and the exit statistics on handmade
//     configurations;
//   - merge of two halves cut where no track is open equals one pass (bit for
//     bit), reset, results-file round trip, option errors, samples at other
//     times ignored;
// and a short run of the W = 50 chute through `granular run`.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <vector>

#include "estimator_test_util.hpp"
#include "granular/io/results.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/scene.hpp"

using namespace granular::io;  // NOLINT(google-build-using-namespace): results files

namespace {

using granular::estimators::test::expect_close_arrays;
using granular::estimators::test::expect_config_error;
using granular::estimators::test::expect_same_arrays;

using namespace granular;
using namespace granular::estimators;

Scene chute(int grains) {
  Scene s;  // the paper's W = 50, H = 300 chute
  s.grains = grains;
  s.collapse_model = CollapseModel::kTC;
  return s;
}

// A synthetic run: positions set by the test, samples delivered at chosen times.
struct Feed {
  Scene scene;
  std::vector<Vec2> r, v;
  std::vector<double> radius, mass;
  explicit Feed(int n)
      : scene(chute(n)), r(std::size_t(n)), v(std::size_t(n)), radius(std::size_t(n), 1.0), mass(std::size_t(n), 1.0) {}
  Sample at(double t) const { return {t, 0, r, v, radius, mass, {}}; }
  void attach(Observer& o, double t) const { o.on_attach(scene, at(t)); }
  void sample(Observer& o, double t) const { o.on_sample(at(t)); }
  void escape(Observer& o, double t, std::uint32_t id) const {
    SieveEvent e;
    e.time = t;
    e.id = id;
    e.outcome = SieveOutcome::kEscaped;
    e.r = r[id];
    e.v_before = e.v_after = v[id];
    o.on_sieve(e);
  }
  void inject(Observer& o, double t, std::uint32_t id) const {
    Injection e;
    e.time = t;
    e.id = id;
    e.r = r[id];
    e.v = v[id];
    o.on_injection(e);
  }
};

const NamedArray& get(const Estimator& e, const std::string& name) { return find_array(e.results(), name); }
double at(const Estimator& e, const std::string& name, std::size_t k = 0) { return get(e, name).f64.at(k); }
std::int64_t count(const Estimator& e, const std::string& name, std::size_t k = 0) { return get(e, name).i64.at(k); }

// Ballistic: grain i falls at speed V and crosses y = 180 at T_i
// (between the samples at multiples of 0.5), with x = u_i (t - T_i), u_i = +-u.
// (T_i = 3 i + 1.25: the first sample after attaching only records positions.)
// It is tagged at the sample T_i + 0.25 (y = 179), where x(0) = u_i / 4, and
// |x(t) - x(0)| = u (t - t_tag) exactly. Grains are 12 apart in y: no pairs.
TEST(Diffusion, BallisticTracersMoveAsUTimesT) {
  const int n = 10;
  const double V = 4.0, u = 0.3, dt = 0.5;
  Feed f(n);
  auto d = make_estimator("diffusion", f.scene, {{"lag_max", "20"}, {"window", "5"}});
  EXPECT_EQ(d->sample_interval(), 0.5);
  const auto place = [&](double t) {
    for (int i = 0; i < n; ++i) {
      const double T = 3.0 * i + 1.25, s = i % 2 ? -1.0 : 1.0;
      f.r[std::size_t(i)] = {s * u * (t - T), 180.0 - V * (t - T)};
      f.v[std::size_t(i)] = {s * u, -V};
    }
  };
  place(0.0);
  f.attach(*d, 0.0);
  for (int k = 1; k <= 120; ++k) {  // to t = 60: every tracer followed for 20
    place(k * dt);
    f.sample(*d, k * dt);
  }
  const NamedArray& lag = get(*d, "lag");
  ASSERT_EQ(lag.size(), 41u);
  EXPECT_EQ(count(*d, "samples"), 120);
  for (std::size_t k = 0; k < lag.size(); ++k) {
    EXPECT_EQ(lag.f64[k], 0.5 * double(k));
    EXPECT_EQ(count(*d, "tracers", k), n) << k;
    const double t = lag.f64[k];
    EXPECT_NEAR(at(*d, "mean_abs_dx", k), u * t, 1e-12 * (1.0 + t)) << k;
    EXPECT_NEAR(at(*d, "mean_dx2", k), u * u * t * t, 1e-12 * (1.0 + t * t)) << k;
    EXPECT_NEAR(at(*d, "mean_dy", k), -V * t, 1e-11 * (1.0 + t)) << k;
    EXPECT_EQ(count(*d, "pairs", k), 0) << k;
    EXPECT_TRUE(std::isnan(at(*d, "pair_distance", k)));
  }
  // Every tracer has the same |dx|: no spread, zero error.
  EXPECT_NEAR(at(*d, "mean_abs_dx_err", 40), 0.0, 1e-12);
  // The reference meets the curve at the last lag with >= half the tracers (all lags here).
  EXPECT_EQ(at(*d, "sqrt_reference_lag"), 20.0);
  EXPECT_NEAR(at(*d, "sqrt_reference", 40), at(*d, "mean_abs_dx", 40), 1e-12);
  EXPECT_NEAR(at(*d, "sqrt_reference", 10), u * 20.0 * std::sqrt(5.0 / 20.0), 1e-12);
  EXPECT_EQ(count(*d, "exits"), 0);
  EXPECT_TRUE(std::isnan(at(*d, "exit_abs_dx")));
}

// A random walk: grain i falls at V = 4 and crosses y0 at T_i = i + 1.25; from
// its tag sample on, x takes a Gaussian step of variance 2 D dt per sample.
// Theory: <dx^2> = 2 D t, <|dx|> = sqrt(2 D t) sqrt(2/pi) = sqrt(4 D t / pi).
TEST(Diffusion, RandomWalkGivesTwoDtAndSlopeOneHalf) {
  const int n = 400;
  const double V = 4.0, D = 0.5, dt = 0.5;
  Feed f(n);
  auto d = make_estimator("diffusion", f.scene, {{"lag_max", "50"}, {"window", "10"}});
  std::mt19937_64 rng(20240611);
  std::normal_distribution<double> step(0.0, std::sqrt(2.0 * D * dt));
  std::vector<double> x(std::size_t(n), 0.0);
  const auto place = [&](double t) {
    for (int i = 0; i < n; ++i) {
      const double T = i + 1.25;
      if (t > T + 0.3) x[std::size_t(i)] += step(rng);  // after the tag sample T + 0.25
      f.r[std::size_t(i)] = {x[std::size_t(i)], 180.0 - V * (t - T)};
    }
  };
  place(0.0);
  f.attach(*d, 0.0);
  for (int k = 1; k <= 2 * (n + 52); ++k) {
    place(k * dt);
    f.sample(*d, k * dt);
  }
  EXPECT_EQ(count(*d, "tracers", 0), n);
  EXPECT_EQ(count(*d, "tracers", 100), n);
  EXPECT_EQ(count(*d, "pairs", 0), 0);  // 4 apart in y at the tag: nobody within 2.2
  double worst = 0.0;
  for (std::size_t k : {2u, 10u, 40u, 100u}) {
    const double t = 0.5 * double(k);
    const double z2 = (at(*d, "mean_dx2", k) - 2.0 * D * t) / at(*d, "mean_dx2_err", k);
    const double z1 =
        (at(*d, "mean_abs_dx", k) - std::sqrt(4.0 * D * t / std::numbers::pi)) / at(*d, "mean_abs_dx_err", k);
    worst = std::max({worst, std::abs(z1), std::abs(z2)});
    EXPECT_LT(std::abs(z2), 3.5) << "t = " << t << ": " << at(*d, "mean_dx2", k) << " +- " << at(*d, "mean_dx2_err", k);
    EXPECT_LT(std::abs(z1), 3.5) << "t = " << t;
    // The error is about the theory's sqrt(2) 2 D t / sqrt(n) for dx^2 (independent tracers).
    EXPECT_NEAR(at(*d, "mean_dx2_err", k) / (std::sqrt(2.0) * 2.0 * D * t / std::sqrt(double(n))), 1.0, 0.35) << t;
  }
  std::printf("random walk: max |z| = %.2f\n", worst);
  // Log-log slope of <|dx|> over t = 1 .. 50 (least squares): 1/2. Its error
  // is about that of ln<|dx|> at the ends, sqrt(1 - 2/pi)/sqrt(2/pi)/sqrt(n)
  // = 0.038 each, over ln 50: sqrt(2) 0.038 / 3.9 = 0.014; 3 of those allowed.
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  int m = 0;
  for (std::size_t k = 2; k <= 100; ++k) {
    const double lx = std::log(0.5 * double(k)), ly = std::log(at(*d, "mean_abs_dx", k));
    sx += lx;
    sy += ly;
    sxx += lx * lx;
    sxy += lx * ly;
    ++m;
  }
  const double slope = (m * sxy - sx * sy) / (m * sxx - sx * sx);
  std::printf("random walk: log-log slope of <|dx|> = %.4f\n", slope);
  EXPECT_NEAR(slope, 0.5, 0.045);
}

// The pair rule: the partner is the nearest grain at the tag sample if within
// pair_distance (2.2).
TEST(Diffusion, NearestNeighbourPairs) {
  Feed f(3);
  auto d = make_estimator("diffusion", f.scene, {{"lag_max", "2"}});
  // 0: the tracer; 1 at 2.0 (the nearest), 2 at 2.15.
  f.r[0] = {0.0, 181.0};
  f.r[1] = {2.0, 181.0};
  f.r[2] = {-2.15, 181.0};
  f.attach(*d, 0.0);
  f.sample(*d, 0.5);
  for (Vec2& r : f.r) r.y = 179.8;  // 0 crosses y0 = 180 within |x| <= 1 (1 and 2 are outside)
  f.sample(*d, 1.0);
  EXPECT_EQ(count(*d, "tracers", 0), 1);
  EXPECT_EQ(count(*d, "pairs", 0), 1);
  EXPECT_DOUBLE_EQ(at(*d, "pair_distance", 0), 2.0);
  EXPECT_DOUBLE_EQ(at(*d, "pair_still_nearest", 0), 1.0);
  EXPECT_DOUBLE_EQ(at(*d, "pair_distance_change", 0), 0.0);
  // Lag 1: the partner moves 3 away; grain 2 (2.15) is now the nearest.
  f.r[1] = {3.0, 179.8};
  f.sample(*d, 1.5);
  EXPECT_EQ(count(*d, "pairs", 1), 1);
  EXPECT_DOUBLE_EQ(at(*d, "pair_distance", 1), 3.0);
  EXPECT_DOUBLE_EQ(at(*d, "pair_separation_x", 1), 3.0);
  EXPECT_DOUBLE_EQ(at(*d, "pair_distance_change", 1), 1.0);
  EXPECT_DOUBLE_EQ(at(*d, "pair_still_nearest", 1), 0.0);
  // Lag 2: the partner escapes (and is re-injected): the pair ends, the tracer goes on.
  f.r[1] = {3.0, 1.0};
  f.escape(*d, 1.7, 1);
  f.r[1] = {10.0, 270.0};
  f.inject(*d, 1.7, 1);
  f.sample(*d, 2.0);
  EXPECT_EQ(count(*d, "tracers", 2), 1);
  EXPECT_EQ(count(*d, "pairs", 2), 0);
}

TEST(Diffusion, NoPartnerBeyondPairDistance) {
  for (const char* pd : {"2.2", "3"}) {
    Feed f(2);
    auto d = make_estimator("diffusion", f.scene, {{"pair_distance", pd}});
    f.r[0] = {0.5, 181.0};
    f.r[1] = {0.5, 183.5};  // 2.5 above the tracer
    f.attach(*d, 0.0);
    f.sample(*d, 0.5);
    f.r[0].y = 179.5;
    f.r[1].y = 182.0;
    f.sample(*d, 1.0);
    EXPECT_EQ(count(*d, "tracers", 0), 1) << pd;
    EXPECT_EQ(count(*d, "pairs", 0), std::string(pd) == "3" ? 1 : 0) << pd;
  }
}

// Tagging rule details: a grain outside |x - x0| <= tag_width/2 is not tagged;
// one that moves up through y0 is not; one needs two samples of one life.
TEST(Diffusion, TaggingRule) {
  Feed f(3);
  auto d = make_estimator("diffusion", f.scene, {{"origin", "5,100"}, {"tag_width", "4"}});
  f.r[0] = {6.9, 101.0};  // crosses at |x - 5| = 1.9: tagged
  f.r[1] = {7.2, 101.0};  // |x - 5| = 2.2 > 2: not tagged
  f.r[2] = {5.0, 99.0};   // moves up through y0: not tagged
  f.attach(*d, 0.0);
  f.sample(*d, 0.5);
  f.r[0].y = f.r[1].y = 99.0;
  f.r[2].y = 101.0;
  f.sample(*d, 1.0);
  EXPECT_EQ(count(*d, "tracers", 0), 1);
  EXPECT_EQ(at(*d, "origin_x"), 5.0);
  // The first sample after attaching only records positions.
  Feed g(1);
  auto e = make_estimator("diffusion", g.scene);
  g.r[0] = {0.0, 179.0};
  g.attach(*e, 0.0);
  g.sample(*e, 0.5);
  EXPECT_EQ(count(*e, "tracers", 0), 0);
}

// Exit statistics: a tracer tagged at x(0) = 0.5 escapes at x = 1.7 after
// lifetime 3.2 - 1.0 = 2.2; its id's new life is not the tracer.
TEST(Diffusion, ExitStatistics) {
  Feed f(2);
  f.r[1] = {20.0, 50.0};
  auto d = make_estimator("diffusion", f.scene, {{"lag_max", "5"}});
  f.r[0] = {0.5, 180.5};
  f.attach(*d, 0.0);
  f.sample(*d, 0.5);
  f.r[0] = {0.5, 179.5};
  f.sample(*d, 1.0);  // tagged, t = 1
  f.r[0] = {1.2, 100.0};
  f.sample(*d, 1.5);
  f.r[0] = {1.7, 1.0};
  f.escape(*d, 3.2, 0);
  f.r[0] = {-3.0, 260.0};
  f.inject(*d, 3.2, 0);
  f.sample(*d, 3.5);
  f.sample(*d, 4.0);
  EXPECT_EQ(count(*d, "exits"), 1);
  EXPECT_DOUBLE_EQ(at(*d, "exit_abs_dx"), 1.2);
  EXPECT_DOUBLE_EQ(at(*d, "exit_rms_dx"), 1.2);
  EXPECT_DOUBLE_EQ(at(*d, "exit_lifetime"), 2.2);
  EXPECT_EQ(count(*d, "tracers", 0), 1);
  EXPECT_EQ(count(*d, "tracers", 1), 1);
  EXPECT_DOUBLE_EQ(at(*d, "mean_abs_dx", 1), 0.7);
  for (std::size_t k = 2; k <= 10; ++k) EXPECT_EQ(count(*d, "tracers", k), 0) << k;
  // The new life crosses y0 again: a new tracer.
  f.r[0] = {-0.5, 179.0};
  f.sample(*d, 4.5);
  EXPECT_EQ(count(*d, "tracers", 0), 2);
}

// Waves: every 60 time units the grains start at y = 200 + 2.5 i and fall at
// 5 with a random walk in x, escape at the floor and wait at the top
// (y = 270) until the next wave. Between waves no track is open, and nobody
// crosses y0 = 180 in the first 0.5 of a wave.
struct Waves {
  Feed f{30};
  std::mt19937_64 rng{7};
  std::vector<bool> waiting = std::vector<bool>(30, false);
  // Positions at sample time t; escapes and injections (at t - 0.01) go to `to`.
  void place(double t, const std::vector<Observer*>& to) {
    const double T = 60.0;
    const double phase = t - T * std::floor(t / T);
    std::normal_distribution<double> step(0.0, 0.3);
    for (std::size_t i = 0; i < f.r.size(); ++i) {
      const double y = 200.0 + 2.5 * double(i) - 5.0 * phase;
      if (phase == 0.0) {
        waiting[i] = false;
        f.r[i] = {0.6 * std::sin(double(i) + t), y};
        continue;
      }
      if (waiting[i]) continue;
      if (y <= 1.0) {
        f.r[i] = {f.r[i].x, 1.0};
        for (Observer* o : to) f.escape(*o, t - 0.01, std::uint32_t(i));
        f.r[i] = {0.0, 270.0};
        for (Observer* o : to) f.inject(*o, t - 0.01, std::uint32_t(i));
        waiting[i] = true;
        continue;
      }
      f.r[i] = {f.r[i].x + step(rng), y};
    }
  }
};

struct Span {
  Estimator* e;
  double from, to;  // attached at `from`; events and samples in (from, to]
};

// Samples every 0.5 over (t_from, t_end].
void drive(Waves& w, const std::vector<Span>& who, double t_from, double t_end) {
  const double dt = 0.5;
  if (t_from == 0.0) {
    w.place(0.0, {});
    for (const Span& s : who) {
      if (s.from == 0.0) w.f.attach(*s.e, 0.0);
    }
  }
  for (int k = static_cast<int>(std::lround(t_from / dt)) + 1; k * dt <= t_end; ++k) {
    const double t = k * dt;
    std::vector<Observer*> to;
    for (const Span& s : who) {
      if (t > s.from && t <= s.to) to.push_back(s.e);
    }
    w.place(t, to);
    for (const Span& s : who) {
      if (t > s.from && t <= s.to) w.f.sample(*s.e, t);
      if (t == s.from) w.f.attach(*s.e, t);
      if (t == s.to) s.e->on_run_end(t);
    }
  }
}

TEST(Diffusion, MergeOfHalvesCutBetweenTracksEqualsOnePass) {
  const Options o{{"lag_max", "20"}, {"window", "10"}};
  Waves a, b;
  auto whole = make_estimator("diffusion", a.f.scene, o);
  drive(a, {{whole.get(), 0.0, 300.0}}, 0.0, 300.0);
  auto first = make_estimator("diffusion", b.f.scene, o);
  auto second = make_estimator("diffusion", b.f.scene, o);
  drive(b, {{first.get(), 0.0, 120.0}, {second.get(), 120.0, 300.0}}, 0.0, 300.0);
  std::printf("waves: %lld tracers, %lld exits, %lld pairs\n", static_cast<long long>(count(*whole, "tracers", 0)),
              static_cast<long long>(count(*whole, "exits")), static_cast<long long>(count(*whole, "pairs", 0)));
  EXPECT_GT(count(*whole, "tracers", 0), 20);
  EXPECT_EQ(count(*whole, "exits"), count(*whole, "tracers", 0));  // every track ends at the sieve
  EXPECT_GT(count(*second, "exits"), 0);
  first->merge(*second);
  expect_same_arrays(first->state(), whole->state(), "merged halves vs one pass: state");
  expect_same_arrays(first->results(), whole->results(), "merged halves vs one pass: results");
  // Replicas merge too (same windows, sums added).
  Waves c;
  c.rng.seed(99);
  auto replica = make_estimator("diffusion", c.f.scene, o);
  drive(c, {{replica.get(), 0.0, 300.0}}, 0.0, 300.0);
  const std::int64_t before = count(*whole, "tracers", 0);
  whole->merge(*replica);
  EXPECT_EQ(count(*whole, "tracers", 0), before + count(*replica, "tracers", 0));
}

TEST(Diffusion, ResetAndResultsFileRoundTrip) {
  const Options o{{"lag_max", "20"}, {"window", "10"}};
  // One estimator reset at t = 120 (its tracers are forgotten) against a fresh
  // one attached at 120, on the same trajectory.
  Waves a, b;
  auto reset = make_estimator("diffusion", a.f.scene, o);
  drive(a, {{reset.get(), 0.0, 300.0}}, 0.0, 120.0);
  EXPECT_GT(find_array(reset->state(), "window_index").size(), 0u);
  reset->reset();
  EXPECT_EQ(find_array(reset->state(), "window_index").size(), 0u);
  drive(a, {{reset.get(), 0.0, 300.0}}, 120.0, 300.0);
  reset->on_run_end(300.0);
  auto fresh = make_estimator("diffusion", b.f.scene, o);
  drive(b, {{fresh.get(), 120.0, 300.0}}, 0.0, 300.0);
  expect_same_arrays(reset->state(), fresh->state(), "reset then observe vs fresh");
  // Results file round trip: state, options and recomputed results.
  const std::string path =
      (std::filesystem::temp_directory_path() / ("granular-diffusion-" + std::to_string(getpid()) + ".h5")).string();
  write_results(path, {fresh.get()}, {{"command", "test"}});
  ResultsFile file = read_results(path);
  ASSERT_EQ(file.estimators.size(), 1u);
  EXPECT_EQ(file.estimators[0]->options(), fresh->options());
  expect_same_arrays(file.estimators[0]->state(), fresh->state(), "file state");
  expect_same_arrays(file.estimators[0]->results(), fresh->results(), "recomputed results");
  EXPECT_GT(count(*file.estimators[0], "exits"), 10);
  std::filesystem::remove(path);
}

// The per-sample lag histogram (tracers at one lag summed in their cell,
// then the cell added into the window) against direct summation over the
// tracers of values computed here from the positions: 4 groups of 32 tracers
// (8 columns x 2 rows x a mate 0.5 away in x, each the other's partner),
// group g tagged at the sample 1.5 + 2.5 g, all in window 0, so each
// (window, lag) sum gets one cell per group and is added in another order
// than tracer by tracer. x random-walks after the tag (no dyadic values).
// Counts must be equal; a sum of n terms S_i may differ by rounding only:
// each way of adding n terms is within (n - 1) eps sum |S_i| of the exact
// sum, and the estimator's dx = ux(t) - ux(0) accumulates k + 1 sample
// differences (each within eps of max|x| = X), so
// |estimator - direct| <= eps (2 n + 2 k + 4) sum_i c_i, with c_i = |S_i| + X
// for the first powers (X + |S_i| with Y = max|y| for dy) and (|dx_i| + X)^2 for dx^2 (a missed or doubled
// tracer changes a sum by O(1), many orders above this).
TEST(Diffusion, LagHistogramEqualsDirectSummationToRounding) {
  const int groups = 4, cols = 8, rows = 2, per_group = cols * rows * 2, n = groups * per_group;
  const double V = 4.0, dt = 0.5;
  const int lags = 21, last = 40;  // samples k = 1 .. 40 (t = 20)
  Feed f(n);
  auto d = make_estimator("diffusion", f.scene,
                          {{"lag_max", "10"}, {"window", "100"}, {"tag_width", "30"}, {"pair_distance", "2.2"}});
  std::mt19937_64 rng(20261217);
  std::normal_distribution<double> step(0.0, 0.15);
  const auto N = static_cast<std::size_t>(n);
  std::vector<double> x0(N), off(N), cross(N);
  for (int g = 0; g < groups; ++g) {
    for (int c = 0; c < cols; ++c) {
      for (int r = 0; r < rows; ++r) {
        for (int m = 0; m < 2; ++m) {
          const std::size_t i = std::size_t(((g * cols + c) * rows + r) * 2 + m);
          x0[i] = -11.3 + 3.1 * c + 0.5 * m + 0.07 * r;
          off[i] = 0.9 * r;           // rows 0.9 apart in y: the mate (0.5) is the nearest at the tag
          cross[i] = 1.25 + 2.5 * g;  // crosses y0 = 180 between the samples 1.0 + 2.5 g and 1.5 + 2.5 g
        }
      }
    }
  }
  // Positions at every sample (k = 0: attach): x fixed until the tag sample, then a random walk.
  std::vector<std::vector<Vec2>> hist(std::size_t(last) + 1, std::vector<Vec2>(N));
  std::vector<double> x = x0;
  for (int k = 0; k <= last; ++k) {
    const double t = k * dt;
    for (std::size_t i = 0; i < N; ++i) {
      if (t > cross[i] + 0.3) x[i] += step(rng);
      hist[std::size_t(k)][i] = {x[i], 180.0 - V * (t - cross[i]) - off[i]};
    }
  }
  for (int k = 0; k <= last; ++k) {
    f.r = hist[std::size_t(k)];
    if (k == 0) {
      f.attach(*d, 0.0);
    } else {
      f.sample(*d, k * dt);
    }
  }
  // Direct sums, tracer by tracer, and the bound's scale per field.
  const double X = 20.0, Y = 300.0;  // > max |x|, max |y| along every path
  std::vector<std::vector<double>> want(9, std::vector<double>(std::size_t(lags), 0.0));
  std::vector<std::vector<double>> scale = want;
  const auto nearest = [&](const std::vector<Vec2>& r, std::size_t i) {
    std::size_t best = i;
    double b2 = std::numeric_limits<double>::infinity();
    for (std::size_t j = 0; j < r.size(); ++j) {
      const double ex = r[j].x - r[i].x, ey = r[j].y - r[i].y;
      if (j != i && ex * ex + ey * ey < b2) b2 = ex * ex + ey * ey, best = j;
    }
    return best;
  };
  for (std::size_t i = 0; i < N; ++i) {
    const int k0 = static_cast<int>(std::lround((cross[i] + 0.25) / dt));  // the tag sample
    const std::size_t mate = i ^ 1u;
    const Vec2 a0 = hist[std::size_t(k0)][i], b0 = hist[std::size_t(k0)][mate];
    ASSERT_EQ(nearest(hist[std::size_t(k0)], i), mate);
    const double d0 = std::hypot(b0.x - a0.x, b0.y - a0.y);
    for (int L = 0; L < lags; ++L) {
      const std::vector<Vec2>& r = hist[std::size_t(k0 + L)];
      const double dx = r[i].x - a0.x, dy = r[i].y - a0.y;
      const double px = r[mate].x - r[i].x, pd = std::hypot(px, r[mate].y - r[i].y);
      const double v[9] = {
          1.0, std::abs(dx), dx * dx, dy, 1.0, std::abs(px), pd, pd - d0, nearest(r, i) == mate ? 1.0 : 0.0};
      const double c[9] = {0.0,
                           std::abs(dx) + X,
                           (std::abs(dx) + X) * (std::abs(dx) + X),
                           std::abs(dy) + Y,
                           0.0,
                           std::abs(px) + X,
                           pd + X,
                           std::abs(pd - d0) + X,
                           0.0};
      for (int q = 0; q < 9; ++q) {
        want[std::size_t(q)][std::size_t(L)] += v[q];
        scale[std::size_t(q)][std::size_t(L)] += c[q];
      }
    }
  }
  const std::vector<NamedArray> st = d->state();
  ASSERT_EQ(find_array(st, "window_index").i64, std::vector<std::int64_t>{0});
  const char* names[9] = {"lag_tracers",     "lag_abs_dx",    "lag_dx2",         "lag_dy",          "lag_pairs",
                          "lag_pair_abs_dx", "lag_pair_dist", "lag_pair_change", "lag_pair_nearest"};
  const double eps = std::numeric_limits<double>::epsilon();
  double worst = 0.0;  // largest |difference| / bound seen
  for (int q = 0; q < 9; ++q) {
    const NamedArray& a = find_array(st, names[q]);
    ASSERT_EQ(a.f64.size(), std::size_t(lags)) << names[q];
    for (int L = 0; L < lags; ++L) {
      const double got = a.f64[std::size_t(L)], ref = want[std::size_t(q)][std::size_t(L)];
      const double bound = eps * (2.0 * n + 2.0 * L + 4.0) * scale[std::size_t(q)][std::size_t(L)];
      if (scale[std::size_t(q)][std::size_t(L)] == 0.0) {
        EXPECT_EQ(got, ref) << names[q] << "[" << L << "]";  // counts: exact
      } else {
        EXPECT_LE(std::abs(got - ref), bound) << names[q] << "[" << L << "] " << got << " vs " << ref;
        worst = std::max(worst, std::abs(got - ref) / bound);
      }
    }
  }
  EXPECT_EQ(find_array(st, "lag_tracers").f64[0], double(n));
  EXPECT_GT(find_array(st, "lag_pair_nearest").f64[std::size_t(lags - 1)], 0.0);
  EXPECT_LT(find_array(st, "lag_pair_nearest").f64[std::size_t(lags - 1)], double(n));  // some partners changed
  std::printf("lag histogram vs direct sums: largest difference %.3g of the rounding bound\n", worst);
}

// Samples at times that are not multiples of sample_interval change nothing
// (a tool may sample more often for another estimator).
TEST(Diffusion, SamplesAtOtherTimesAreIgnored) {
  Waves a, b;
  auto plain = make_estimator("diffusion", a.f.scene, {{"window", "10"}});
  auto busy = make_estimator("diffusion", b.f.scene, {{"window", "10"}});
  a.place(0.0, {});
  b.place(0.0, {});
  a.f.attach(*plain, 0.0);
  b.f.attach(*busy, 0.0);
  for (int k = 1; k <= 800; ++k) {
    const double t = 0.25 * k;
    if (k % 2 == 0) {
      a.place(t, {plain.get()});
      a.f.sample(*plain, t);
      b.place(t, {busy.get()});
    }
    b.f.sample(*busy, t);  // in between: the positions of the last multiple of 0.5
  }
  expect_same_arrays(plain->state(), busy->state(), "sampled every 0.25 vs 0.5");
  EXPECT_EQ(count(*busy, "samples"), 400);
  EXPECT_GT(count(*busy, "tracers", 0), 5);
}

TEST(Diffusion, BadOptionsAreRefusedWithTheKey) {
  const Scene s = chute(10);
  const auto expect_message = [&](const Options& o, const std::string& text) {
    expect_config_error("diffusion", s, o, text);
  };
  expect_message({{"origin", "0,400"}}, "diffusion: origin = 0,400: must lie inside the domain [-25, 25] x [0, 300]");
  expect_message({{"origin", "3"}}, "diffusion: origin = 3: must be two numbers x0,y0");
  expect_message({{"tag_width", "0"}}, "diffusion: tag_width = 0: must be > 0");
  expect_message({{"lag_max", "-1"}}, "diffusion: lag_max = -1: must be > 0");
  expect_message({{"sample_interval", "abc"}}, "diffusion: sample_interval = abc: must be a number");
  expect_message({{"pair_distance", "-2"}}, "diffusion: pair_distance = -2: must be >= 0");
  expect_message({{"lag_max", "1e6"}},
                 "diffusion: lag_max = 1000000: lag_max / sample_interval = 2000000: more than 1e5 lags");
  expect_message({{"strip", "4"}}, "diffusion: strip = 4: unknown option");
  Scene small = s;
  small.height = 80.0;
  try {
    make_estimator("diffusion", small);
    FAIL() << "default origin outside a low scene";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("diffusion: origin = 0,180: must lie inside the domain [-25, 25] x [0, 80]"),
              std::string::npos)
        << e.what();
  }
  // Options round-trip: the estimator rebuilt from options() is identical.
  auto d = make_estimator("diffusion", s, {{"origin", "1.5,170"}, {"lag_max", "7"}, {"diffusion.tag_width", "3"}});
  EXPECT_EQ(d->options().at("origin"), "1.5,170");
  EXPECT_EQ(d->options().at("tag_width"), "3");
  EXPECT_EQ(make_estimator("diffusion", s, d->options())->options(), d->options());
  EXPECT_EQ(get(*d, "lag").size(), 15u);
}

// The W = 50 chute through `granular run`: the tool schedules samples at the
// smallest interval asked for (diffusion's 0.5); correlation uses every second
// one (its 1.0). A short run: the file's arrays, not the physics.
TEST(Diffusion, ChuteRunThroughTheTool) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("granular-diffusion-cli-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const std::string out = (dir / "results.h5").string();
  const std::string cmd = "'" GRANULAR_BINARY_DIR "/tools/granular' run '" GRANULAR_SOURCE_DIR
                          "/data/scenes/chute-w50-mu0.9-p0.5.toml' --transient 1e6 --collisions 1.5e6"
                          " --estimators diffusion,correlation --set window=0.5 --out '" +
                          out + "' >'" + (dir / "log.txt").string() + "' 2>&1";
  const int status = std::system(cmd.c_str());
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << cmd;
  ResultsFile f = read_results(out);
  ASSERT_EQ(f.estimators.size(), 2u);
  const double t0 = std::stod(f.run.at("time_start")), t1 = std::stod(f.run.at("time_end"));
  // Samples fall on k * 0.5 after the start, up to the end.
  const auto multiples = [&](double dt) { return std::floor(t1 / dt) - std::floor(t0 / dt); };
  const bool first_is_d = f.estimators[0]->name() == "diffusion";
  const Estimator& d = *f.estimators[first_is_d ? 0 : 1];
  const Estimator& c = *f.estimators[first_is_d ? 1 : 0];
  ASSERT_EQ(d.name(), "diffusion");
  ASSERT_EQ(c.name(), "correlation");
  EXPECT_GT(multiples(0.5), 1.0);
  EXPECT_EQ(double(count(d, "samples")), multiples(0.5));
  EXPECT_EQ(double(count(c, "samples")), multiples(1.0));
  EXPECT_EQ(get(d, "lag").size(), 401u);
  EXPECT_EQ(get(d, "mean_abs_dx_err").size(), 401u);
  for (std::size_t k = 0; k < 401; ++k) {
    EXPECT_EQ(std::isfinite(at(d, "mean_abs_dx", k)), count(d, "tracers", k) > 0) << k;
  }
  ASSERT_EQ(get(c, "xi").size(), 25u);
  EXPECT_DOUBLE_EQ(get(c, "xi").f64[0], -0.48);
  for (std::size_t b = 0; b < 25; ++b) {
    if (b == 12) continue;  // the reference bin's distinct pairs need two grains there at once
    EXPECT_GT(get(c, "pairs").i64[b], 0) << b;
    EXPECT_TRUE(std::isfinite(at(c, "cvx", b))) << b;
  }
  std::printf("chute: %.2f time, %lld samples, %lld tracers, cvx_norm(xi=0.2) = %.3f\n", t1 - t0,
              static_cast<long long>(count(d, "samples")), static_cast<long long>(count(d, "tracers", 0)),
              at(c, "cvx_norm", 22));
  fs::remove_all(dir);
}

}  // namespace
