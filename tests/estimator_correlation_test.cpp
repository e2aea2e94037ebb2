// The correlation estimator (docs/estimators.md, "correlation"): the velocity
// covariance <dv_a(r0) dv_a(r)> across x from a reference bin, against
// (x - x0)/W. Synthetic samples built here (no engine) drive it as an Observer
// on a chute Scene, so the expected values are known from theory:
//   - v_x = A + noise (A common to every grain of a sample, Var A = 1, noise
//     variance 1/4): C_b = Var A = 1 for every bin, normalised
//     Var A / (Var A + Var noise) = 0.8, within the estimated error bars;
//   - independent velocities: C_b = 0 within the error bars;
//   - the xi axis for W = 50 and W = 100 and an off-centre origin;
//   - merge of halves = one pass (sums bit-equal), reset, results-file round
//     trip, samples at other times ignored, option errors.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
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

// Grains on a grid in the strip around y0 = 133 (4 per bin of width 2, 4 rows
// within |y - 133| <= 1.5) and as many outside it (y = 140, 120: ignored).
struct Feed {
  Scene scene;
  std::vector<Vec2> r, v;
  std::vector<double> radius, mass;
  std::size_t in_strip = 0;
  explicit Feed(double width) {
    scene.width = width;
    scene.collapse_model = CollapseModel::kTC;
    const int bins = static_cast<int>(width / 2.0);
    for (int b = 0; b < bins; ++b) {
      const double xc = -0.5 * width + 1.0 + 2.0 * b;
      for (int q = 0; q < 4; ++q) r.push_back({xc - 0.75 + 0.5 * q, 133.0 - 1.5 + double(q)});
    }
    in_strip = r.size();
    for (int b = 0; b < bins; ++b) {
      const double xc = -0.5 * width + 1.0 + 2.0 * b;
      r.push_back({xc, 140.0});
      r.push_back({xc, 120.0});
    }
    scene.grains = static_cast<int>(r.size());
    v.assign(r.size(), Vec2{});
    radius.assign(r.size(), 1.0);
    mass.assign(r.size(), 1.0);
  }
  Sample at(double t) const { return {t, 0, r, v, radius, mass, {}}; }
};

const NamedArray& get(const Estimator& e, const std::string& name) { return find_array(e.results(), name); }

// Velocities of sample k: v_x = common * A_k + noise, v_y independent, N(0, 1).
// Grains outside the strip get huge velocities (they must not count).
void velocities(Feed& f, std::mt19937_64& rng, double common) {
  std::normal_distribution<double> n01(0.0, 1.0);
  const double A = n01(rng);
  for (std::size_t i = 0; i < f.r.size(); ++i) {
    if (i < f.in_strip) {
      f.v[i] = {common * A + (common > 0.0 ? 0.5 : 1.0) * n01(rng), n01(rng)};
    } else {
      f.v[i] = {100.0 * n01(rng) + 50.0, 100.0};
    }
  }
}

// Samples at t = 1 .. n (every sample_interval = 1).
void run(Feed& f, Estimator& e, std::mt19937_64& rng, double common, int from, int to) {
  if (from == 0) e.on_attach(f.scene, f.at(0.0));
  for (int k = from + 1; k <= to; ++k) {
    velocities(f, rng, common);
    e.on_sample(f.at(double(k)));
  }
  e.on_run_end(double(to));
}

TEST(Correlation, CommonMotionGivesItsVariance) {
  Feed f(50.0);
  auto c = make_estimator("correlation", f.scene, {{"window", "10"}});
  EXPECT_EQ(c->sample_interval(), 1.0);
  std::mt19937_64 rng(11);
  run(f, *c, rng, 1.0, 0, 2000);
  const NamedArray& x = get(*c, "x");
  ASSERT_EQ(x.size(), 25u);
  EXPECT_EQ(find_array(c->results(), "samples").i64[0], 2000);
  const NamedArray& pairs = get(*c, "pairs");
  double worst = 0.0, mean_norm = 0.0;
  for (std::size_t b = 0; b < 25; ++b) {
    EXPECT_EQ(pairs.i64[b], b == 12 ? 2000 * 4 * 3 : 2000 * 16) << b;  // distinct pairs in the reference bin
    EXPECT_NEAR(get(*c, "occupancy").f64[b], 4.0, 1e-12);
    // Theory: Var A = 1 (the sample estimate of a covariance over 2000
    // samples is biased by -1/2000: negligible against the error ~0.03).
    const double z = (get(*c, "cvx").f64[b] - 1.0) / get(*c, "cvx_err").f64[b];
    const double zn = (get(*c, "cvx_norm").f64[b] - 0.8) / get(*c, "cvx_norm_err").f64[b];
    const double zy = get(*c, "cvy").f64[b] / get(*c, "cvy_err").f64[b];
    worst = std::max({worst, std::abs(z), std::abs(zn), std::abs(zy)});
    EXPECT_LT(std::abs(z), 4.0) << b;
    EXPECT_LT(std::abs(zn), 4.0) << b;
    EXPECT_LT(std::abs(zy), 4.0) << b;
    mean_norm += get(*c, "cvx_norm").f64[b] / 25.0;
  }
  std::printf("common motion: cvx_norm mean over bins %.4f (theory 0.8), max |z| %.2f\n", mean_norm, worst);
  // The reference variance: Var A + Var noise = 1.25 (v_y: 1).
  const NamedArray& rv = get(*c, "ref_variance");
  const NamedArray& rve = get(*c, "ref_variance_err");
  EXPECT_LT(std::abs(rv.f64[0] - 1.25) / rve.f64[0], 4.0) << rv.f64[0] << " +- " << rve.f64[0];
  EXPECT_LT(std::abs(rv.f64[1] - 1.0) / rve.f64[1], 4.0) << rv.f64[1] << " +- " << rve.f64[1];
  // The error of cvx is about that of a variance of A from 2000 samples, sqrt(2/2000) = 0.032.
  EXPECT_NEAR(get(*c, "cvx_err").f64[3] / std::sqrt(2.0 / 2000.0), 1.0, 0.35);
}

TEST(Correlation, IndependentVelocitiesAreUncorrelated) {
  Feed f(50.0);
  auto c = make_estimator("correlation", f.scene, {{"window", "10"}});
  std::mt19937_64 rng(12);
  run(f, *c, rng, 0.0, 0, 2000);
  double chi2 = 0.0, worst = 0.0;
  for (std::size_t b = 0; b < 25; ++b) {
    for (const char* name : {"cvx", "cvy", "cvx_norm", "cvy_norm"}) {
      const double z = get(*c, name).f64[b] / get(*c, std::string(name) + "_err").f64[b];
      worst = std::max(worst, std::abs(z));
      EXPECT_LT(std::abs(z), 4.0) << name << "[" << b << "]";
      if (std::string(name) == "cvx") chi2 += z * z;
    }
  }
  std::printf("independent: chi2/n of cvx = %.2f over 25 bins, max |z| %.2f\n", chi2 / 25.0, worst);
  EXPECT_LT(chi2 / 25.0, 2.0);
  EXPECT_LT(std::abs(get(*c, "ref_variance").f64[0] - 1.0), 4.0 * get(*c, "ref_variance_err").f64[0]);
}

TEST(Correlation, XiAxisScalesWithTheWidth) {
  for (double W : {50.0, 100.0}) {
    Feed f(W);
    auto c = make_estimator("correlation", f.scene);
    const NamedArray& x = get(*c, "x");
    const NamedArray& xi = get(*c, "xi");
    const std::size_t nb = W == 50.0 ? 25 : 51;  // W = 100: the bins centred on the walls overlap the domain
    ASSERT_EQ(x.size(), nb) << W;
    for (std::size_t b = 0; b < nb; ++b) {
      const double k = double(b) - double(nb / 2);
      EXPECT_DOUBLE_EQ(x.f64[b], 2.0 * k) << W;
      EXPECT_DOUBLE_EQ(xi.f64[b], 2.0 * k / W) << W;
    }
    EXPECT_DOUBLE_EQ(xi.f64.front(), W == 50.0 ? -0.48 : -0.5);
    EXPECT_EQ(find_array(c->results(), "width").f64[0], W);
  }
  // Off centre: x0 = 10 in W = 50: bins from -24 to 24, xi from -0.68 to 0.28.
  Feed f(50.0);
  auto c = make_estimator("correlation", f.scene, {{"origin", "10,133"}});
  const NamedArray& x = get(*c, "x");
  ASSERT_EQ(x.size(), 25u);
  EXPECT_DOUBLE_EQ(x.f64.front(), -24.0);
  EXPECT_DOUBLE_EQ(x.f64.back(), 24.0);
  EXPECT_DOUBLE_EQ(get(*c, "xi").f64.front(), -0.68);
  EXPECT_DOUBLE_EQ(get(*c, "xi").f64.back(), 0.28);
}

// The estimator from a reference at x0 = 10 pairs the reference bin's grains
// with every bin: with the common motion, cvx is Var A everywhere there too.
TEST(Correlation, OffCentreReference) {
  Feed f(50.0);
  auto c = make_estimator("correlation", f.scene, {{"origin", "10,133"}, {"window", "10"}});
  std::mt19937_64 rng(13);
  run(f, *c, rng, 1.0, 0, 1000);
  const NamedArray& pairs = get(*c, "pairs");
  EXPECT_EQ(pairs.i64[17], 1000 * 12);  // the reference bin (x = 10)
  EXPECT_EQ(pairs.i64[0], 1000 * 16);
  for (std::size_t b = 0; b < 25; ++b) {
    EXPECT_LT(std::abs(get(*c, "cvx").f64[b] - 1.0), 4.0 * get(*c, "cvx_err").f64[b]) << b;
  }
}

TEST(Correlation, MergeOfHalvesResetAndRoundTrip) {
  const Options o{{"window", "10"}};
  Feed f(50.0);
  std::mt19937_64 r1(5), r2(5), r3(5);
  auto whole = make_estimator("correlation", f.scene, o);
  run(f, *whole, r1, 1.0, 0, 1000);
  // Halves cut at t = 399 (the samples of window 40, t = 400 .. 409, all go to
  // the second half, so every window's additions are in the same order): the
  // sums are bit-equal.
  auto first = make_estimator("correlation", f.scene, o);
  auto second = make_estimator("correlation", f.scene, o);
  run(f, *first, r2, 1.0, 0, 399);
  second->on_attach(f.scene, f.at(399.0));
  run(f, *second, r2, 1.0, 399, 1000);
  first->merge(*second);
  expect_same_arrays(first->state(), whole->state(), "merged halves vs one pass: state");
  expect_same_arrays(first->results(), whole->results(), "merged halves vs one pass: results");
  // Reset at 399 against a fresh estimator attached at 399.
  auto reset = make_estimator("correlation", f.scene, o);
  run(f, *reset, r3, 1.0, 0, 399);
  reset->reset();
  EXPECT_EQ(find_array(reset->state(), "window_index").size(), 0u);
  run(f, *reset, r3, 1.0, 399, 1000);
  expect_same_arrays(reset->state(), second->state(), "reset then observe vs fresh");
  // Results file round trip.
  const std::string path =
      (std::filesystem::temp_directory_path() / ("granular-correlation-" + std::to_string(getpid()) + ".h5")).string();
  write_results(path, {whole.get()}, {{"command", "test"}});
  ResultsFile file = read_results(path);
  ASSERT_EQ(file.estimators.size(), 1u);
  EXPECT_EQ(file.estimators[0]->options(), whole->options());
  expect_same_arrays(file.estimators[0]->state(), whole->state(), "file state");
  expect_same_arrays(file.estimators[0]->results(), whole->results(), "recomputed results");
  expect_same_arrays(read_arrays(path, "/estimators/correlation/results"), whole->results(), "stored results");
  std::filesystem::remove(path);
}

// Samples at times that are not multiples of sample_interval (a tool sampling
// more often for another estimator) are ignored.
TEST(Correlation, SamplesAtOtherTimesAreIgnored) {
  Feed f(50.0);
  auto plain = make_estimator("correlation", f.scene);
  auto busy = make_estimator("correlation", f.scene);
  std::mt19937_64 rng(3);
  plain->on_attach(f.scene, f.at(0.0));
  busy->on_attach(f.scene, f.at(0.0));
  for (int k = 1; k <= 200; ++k) {
    velocities(f, rng, 1.0);
    busy->on_sample(f.at(0.5 * k));
    if (k % 2 == 0) plain->on_sample(f.at(0.5 * k));
  }
  expect_same_arrays(plain->state(), busy->state(), "every 0.5 vs every 1");
  EXPECT_EQ(find_array(busy->results(), "samples").i64[0], 100);
}

TEST(Correlation, BadOptionsAreRefusedWithTheKey) {
  Scene s;
  const auto expect_message = [&](const Scene& scene, const Options& o, const std::string& text) {
    expect_config_error("correlation", scene, o, text);
  };
  expect_message(s, {{"origin", "30,133"}},
                 "correlation: origin = 30,133: must lie inside the domain [-25, 25] x [0, 300]");
  expect_message(s, {{"origin", "0;1;2"}}, "correlation: origin = 0;1;2: must be two numbers x0,y0");
  expect_message(s, {{"strip", "0"}}, "correlation: strip = 0: must be > 0 (length)");
  expect_message(s, {{"bin_width", "-2"}}, "correlation: bin_width = -2: must be > 0 (length)");
  expect_message(s, {{"bin_width", "1e-4"}}, "correlation: bin_width = 0.0001: more than 1e5 bins");
  expect_message(s, {{"sample_interval", "0"}}, "correlation: sample_interval = 0: must be > 0 (time)");
  expect_message(s, {{"lag_max", "3"}}, "correlation: lag_max = 3: unknown option");
  Scene low = s;
  low.height = 100.0;
  expect_message(low, {}, "correlation: origin = 0,133: must lie inside the domain [-25, 25] x [0, 100]");
  auto c = make_estimator("correlation", s, {{"correlation.strip", "6"}, {"diffusion.lag_max", "3"}});
  EXPECT_EQ(c->options().at("strip"), "6");
  EXPECT_EQ(make_estimator("correlation", s, c->options())->options(), c->options());
}

}  // namespace
