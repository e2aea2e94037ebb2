// free-times (docs/estimators.md, "free-times"): exactness against an
// independent per-event recomputation, the physics of a dilute elastic gas
// (mean free time identity, Enskog's mean free path), and the framework:
// merging halves and replicas, files, options, censoring, and the raw-value
// sample (the raw_cap flights with the smallest keys: uniform over the run).
#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <numbers>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include "estimator_test_util.hpp"
#include "granular/io/results.hpp"
#include "granular/engine.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/scene.hpp"

using namespace granular::io;  // NOLINT(google-build-using-namespace): results files

namespace {

using granular::estimators::test::expect_close_arrays;
using granular::estimators::test::expect_config_error;
using granular::estimators::test::expect_same_arrays;
using granular::estimators::test::small_chute;

using namespace granular;
using namespace granular::estimators;

constexpr double kPi = std::numbers::pi;

// Elastic monodisperse disks (diameter 2) in a periodic box at area fraction eta.
Scene elastic_gas(int n, double eta, std::uint64_t seed) {
  Scene s;
  s.name = "elastic gas";
  s.domain = DomainKind::kPeriodic;
  s.sieve = false;
  s.gravity = {0.0, 0.0};
  s.grains = n;
  s.width = s.height = std::sqrt(n * kPi / eta);
  s.eps_d = 0.0;
  s.mu = 1.0;
  s.mu_wall = 1.0;
  s.init = InitKind::kRandom;
  s.seed = seed;
  return s;
}

// Gauss-Legendre 5 points on [0, S] split in 16: int |v + g s| ds, for the
// independent arc length (smooth integrand: the speed vanishes only for a
// grain moving exactly along g).
double arc_numeric(Vec2 v, Vec2 g, double S) {
  static const double x[5] = {-0.9061798459386640, -0.5384693101056831, 0.0, 0.5384693101056831, 0.9061798459386640};
  static const double w[5] = {0.2369268850561891, 0.4786286704993665, 0.5688888888888889, 0.4786286704993665,
                              0.2369268850561891};
  double sum = 0.0;
  const int parts = 16;
  const double h = S / parts;
  for (int p = 0; p < parts; ++p) {
    for (int k = 0; k < 5; ++k) {
      const double s = h * (p + 0.5 * (1.0 + x[k]));
      sum += 0.5 * h * w[k] * norm(v + g * s);
    }
  }
  return sum;
}

struct Ref {
  double tau, chord, arc;
};

// The independent recomputation: every grain's last pair collision (time,
// position), its velocity and arc since then, from the engine's records
// alone. Injections and escapes make the start unknown.
class Independent : public Observer {
 public:
  explicit Independent(const Scene& s) : g_(s.gravity), periodic_(s.domain == DomainKind::kPeriodic), L_(s.width) {}
  std::uint32_t wants() const override { return kPairEvents | kWallEvents | kSieveEvents | kInjectionEvents; }
  void on_attach(const Scene& s, const Sample& st) override {
    t_attach = st.time;
    grains_.assign(std::size_t(s.grains), G{});
  }
  void on_pair(const PairCollision& e) override {
    end(e.i, e.time, e.r1, e.v1_before, e.v1_after);
    end(e.j, e.time, e.r2, e.v2_before, e.v2_after);
  }
  void on_wall(const WallCollision& e) override { bend(e.id, e.time, e.v_after); }
  void on_sieve(const SieveEvent& e) override {
    if (e.outcome == SieveOutcome::kReflected) {
      bend(e.id, e.time, e.v_after);
      return;
    }
    G& g = grains_[e.id];
    if (g.known) {
      g.arc += arc_numeric(g.v, g_, e.time - g.tv);
      escapes.push_back({e.time - g.t0, 0.0, g.arc});
    }
    g = G{};
    g.dead = true;
  }
  void on_injection(const Injection& e) override { grains_[e.id] = G{}; }

  std::vector<Ref> flights, escapes;
  std::vector<double> first_collision;  // per grain: time of its first pair collision
  double t_attach = 0.0;
  int walls_in_flight = 0;  // completed flights that met a wall or the sieve

 private:
  struct G {
    bool known = false, dead = false, seen = false, bent = false;
    double t0 = 0, tv = 0, arc = 0;
    Vec2 r0, v;
  };
  void bend(std::uint32_t id, double t, Vec2 va) {
    G& g = grains_[id];
    if (!g.known) return;
    g.arc += arc_numeric(g.v, g_, t - g.tv);
    g.tv = t;
    g.v = va;
    g.bent = true;
  }
  void end(std::uint32_t id, double t, Vec2 r, Vec2 /*vb*/, Vec2 va) {
    G& g = grains_[id];
    if (!g.seen) first_collision.push_back(t);
    g.seen = true;
    if (g.known) {
      g.arc += arc_numeric(g.v, g_, t - g.tv);
      Vec2 d = r - g.r0;
      if (periodic_) {  // no gravity, no walls: the displacement is v tau exactly
        const Vec2 disp = g.v * (t - g.t0);
        d.x += L_ * std::round((disp.x - d.x) / L_);
        d.y += L_ * std::round((disp.y - d.y) / L_);
      }
      flights.push_back({t - g.t0, norm(d), g.arc});
      if (g.bent) ++walls_in_flight;
    }
    g.known = true;
    g.bent = false;
    g.t0 = g.tv = t;
    g.r0 = r;
    g.v = va;
    g.arc = 0.0;
  }
  Vec2 g_;
  bool periodic_;
  double L_;
  std::vector<G> grains_;
};

const std::vector<double>& f64(const std::vector<NamedArray>& a, const char* n) { return find_array(a, n).f64; }
const std::vector<std::int64_t>& i64(const std::vector<NamedArray>& a, const char* n) { return find_array(a, n).i64; }
double value(const Estimator& e, const char* n) { return find_array(e.results(), n).f64.at(0); }
std::int64_t ivalue(const Estimator& e, const char* n) { return find_array(e.results(), n).i64.at(0); }

// Completed (not censored) raw entries of `name`.
std::vector<double> completed(const std::vector<NamedArray>& st, const char* name) {
  std::vector<double> out;
  const auto& c = i64(st, "raw_censored");
  const auto& v = f64(st, name);
  for (std::size_t k = 0; k < v.size(); ++k) {
    if (c[k] == 0) out.push_back(v[k]);
  }
  return out;
}

// The completed raw entries and the independent flights, each sorted by
// (tau, chord): the raw values are stored by window and sample key, not in
// the order the flights ended.
void sort_flights(std::vector<double>& tau, std::vector<double>& chord, std::vector<double>& arc) {
  std::vector<std::size_t> idx(tau.size());
  for (std::size_t k = 0; k < idx.size(); ++k) idx[k] = k;
  std::sort(idx.begin(), idx.end(),
            [&](std::size_t a, std::size_t b) { return std::tie(tau[a], chord[a]) < std::tie(tau[b], chord[b]); });
  std::vector<double> t, c, r;
  for (std::size_t k : idx) t.push_back(tau[k]), c.push_back(chord[k]), r.push_back(arc[k]);
  tau.swap(t), chord.swap(c), arc.swap(r);
}
void sort_flights(std::vector<Ref>& f) {
  std::sort(f.begin(), f.end(),
            [](const Ref& a, const Ref& b) { return std::tie(a.tau, a.chord) < std::tie(b.tau, b.chord); });
}

// The sample keys of a state, as the unsigned words they are compared as.
std::vector<std::uint64_t> keys(const std::vector<NamedArray>& st) {
  std::vector<std::uint64_t> k;
  for (std::int64_t v : i64(st, "raw_key")) k.push_back(std::bit_cast<std::uint64_t>(v));
  return k;
}

std::string tmp(const std::string& tag) {
  return (std::filesystem::temp_directory_path() / ("granular_free_times_" + tag + ".h5")).string();
}

// --- exactness ---------------------------------------------------------------------

TEST(FreeTimes, ChuteEveryFlightEqualsTheIndependentRecomputation) {
  const Scene s = small_chute(3);
  Engine e(s);
  e.run({.collisions = 20000});
  auto est = make_estimator("free-times", s, {{"window", "0.25"}});
  Independent ref(s);
  e.attach(&ref);
  e.attach(est.get());
  e.run({.duration = 2.0});
  const std::vector<NamedArray> st = est->state();
  std::vector<double> tau = completed(st, "raw_time"), chord = completed(st, "raw_chord"),
                      arc = completed(st, "raw_path");
  ASSERT_EQ(tau.size(), ref.flights.size());
  ASSERT_GT(tau.size(), 5000u);
  sort_flights(tau, chord, arc);
  sort_flights(ref.flights);
  EXPECT_EQ(ivalue(*est, "flights"), std::int64_t(tau.size()));
  double worst_arc = 0.0, min_excess = 1e300;
  for (std::size_t k = 0; k < tau.size(); ++k) {
    // Same differences of the engine's times and positions: equal bits.
    ASSERT_EQ(tau[k], ref.flights[k].tau) << k;
    ASSERT_EQ(chord[k], ref.flights[k].chord) << k;
    // Closed-form arc against 80-point Gauss-Legendre quadrature.
    worst_arc = std::max(worst_arc, std::abs(arc[k] - ref.flights[k].arc) / ref.flights[k].arc);
    // Under gravity the arc is longer than the chord (up to the positions'
    // rounding, ~1e-14 absolute at |r| ~ 80).
    min_excess = std::min(min_excess, arc[k] - chord[k]);
  }
  std::printf(
      "%zu flights (%d bent by walls or the sieve), %zu escapes; arc vs quadrature: %.2e relative; "
      "min(arc - chord) = %.2e\n",
      tau.size(), ref.walls_in_flight, ref.escapes.size(), worst_arc, min_excess);
  EXPECT_LT(worst_arc, 1e-10);
  EXPECT_GT(min_excess, -1e-12);
  EXPECT_GT(ref.walls_in_flight, 100);
  // Escapes: right-censored entries, counted in `censored`; the flights open
  // at the end follow (raw_open of them).
  const std::int64_t open = i64(st, "raw_open").at(0);
  const auto& cen = i64(st, "raw_censored");
  const std::int64_t n_censored = std::count(cen.begin(), cen.end(), 1);
  EXPECT_EQ(ivalue(*est, "censored"), std::int64_t(ref.escapes.size()));
  EXPECT_EQ(n_censored, std::int64_t(ref.escapes.size()) + open);
  EXPECT_GT(ref.escapes.size(), 0u);
  EXPECT_GT(open, 200);  // nearly every grain has collided
  for (std::size_t k = cen.size() - std::size_t(open); k < cen.size(); ++k) EXPECT_EQ(cen[k], 1);
}

TEST(FreeTimes, PeriodicGasArcEqualsChordEqualsSpeedTimesTau) {
  const Scene s = elastic_gas(100, 0.1, 7);
  Engine e(s);
  e.run({.collisions = 2000});
  auto est = make_estimator("free-times", s, {{"window", "20"}});
  Independent ref(s);
  e.attach(&ref);
  e.attach(est.get());
  e.run({.collisions = 20000});
  const std::vector<NamedArray> st = est->state();
  std::vector<double> tau = completed(st, "raw_time"), chord = completed(st, "raw_chord"),
                      arc = completed(st, "raw_path");
  ASSERT_EQ(tau.size(), ref.flights.size());
  ASSERT_GT(tau.size(), 30000u);
  sort_flights(tau, chord, arc);
  sort_flights(ref.flights);
  double worst = 0.0, longest = 0.0;
  for (std::size_t k = 0; k < tau.size(); ++k) {
    ASSERT_EQ(tau[k], ref.flights[k].tau) << k;
    // No gravity, no walls: arc = |v| tau = chord (to the positions' rounding;
    // chords longer than half the box use the image of v tau).
    worst = std::max(worst, std::abs(arc[k] - ref.flights[k].arc) / ref.flights[k].arc);
    EXPECT_NEAR(chord[k], arc[k], 1e-11 * (1.0 + arc[k])) << k;
    EXPECT_NEAR(chord[k], ref.flights[k].chord, 1e-11 * (1.0 + arc[k])) << k;
    longest = std::max(longest, arc[k]);
  }
  EXPECT_LT(worst, 1e-13);
  std::printf("longest flight %.1f (box %.1f)\n", longest, s.width);
}

// --- physics -----------------------------------------------------------------------

TEST(FreeTimes, DiluteElasticGasMeanFreeTimeAndEnskogMeanFreePath) {
  const double eta = 0.1;
  const Scene s = elastic_gas(200, eta, 21);
  Engine e(s);
  e.run({.collisions = 4000});  // 40 per grain: melted from the random start
  auto est = make_estimator("free-times", s, {{"window", "60"}});
  Independent ref(s);
  e.attach(&ref);
  e.attach(est.get());
  const double t_start = e.time();
  const std::uint64_t c0 = e.counters().collisions;
  e.run({.collisions = 200000});
  const double T = e.time() - t_start;
  const double C = double(e.counters().collisions - c0);
  const std::vector<NamedArray> st = est->state();
  const double n_flights = double(ivalue(*est, "flights"));
  // Every grain collided: each collision ends two flights, the first of each
  // grain ends none that counts.
  ASSERT_EQ(ref.first_collision.size(), 200u);
  EXPECT_EQ(n_flights, 2.0 * C - 200.0);
  // The identity: N T = sum of the completed free times + the open ones (the
  // censored raw entries) + the time from attach to each grain's first
  // collision (independent), to rounding.
  double sum_raw = 0.0, sum_first = 0.0;
  for (double t : f64(st, "raw_time")) sum_raw += t;
  for (double t : ref.first_collision) sum_first += t - ref.t_attach;
  EXPECT_NEAR(sum_raw + sum_first, 200.0 * T, 1e-9 * 200.0 * T);
  // Hence the mean free time is 2 N T / (2 C) up to the open and first
  // pieces; against the independent flights it is exact.
  double sum_ref = 0.0;
  for (const Ref& r : ref.flights) sum_ref += r.tau;
  const double mft = value(*est, "mean_free_time");
  EXPECT_NEAR(mft, sum_ref / double(ref.flights.size()), 1e-12 * mft);
  EXPECT_NEAR(mft, 200.0 * T / (2.0 * C), 0.01 * mft);
  // Enskog: mean free path of hard disks of diameter sigma at number density
  // n: l = <|v|> / omega_E = 1 / (2 sqrt(2) n sigma chi), with Henderson's
  // contact value chi = (1 - 7 eta/16) / (1 - eta)^2 (as in
  // elastic_gas_test). Tolerance: 3 error bars + 1.5% (Henderson is accurate
  // to < 0.01% at eta = 0.1, but Enskog's molecular chaos and the
  // finite box of 200 disks are not: elastic_gas_test allows 1% on omega).
  const double n = 200.0 / (s.width * s.height), sigma = 2.0;
  const double chi = (1.0 - 7.0 * eta / 16.0) / ((1.0 - eta) * (1.0 - eta));
  const double l_enskog = 1.0 / (2.0 * std::sqrt(2.0) * n * sigma * chi);
  const double l = value(*est, "mean_free_path"), l_err = value(*est, "mean_free_path_err");
  // Free times: for a constant collision rate the survival would be
  // exp(-tau/<tau>); the rate depends on the grain's speed, so it is only
  // close to that. Measured: the fraction above <tau>.
  const std::vector<double> tau = completed(st, "raw_time");
  const double above = double(std::count_if(tau.begin(), tau.end(), [&](double t) { return t > mft; })) / tau.size();
  // The density integrates to the fraction in range, the survival starts at 1.
  const auto& d = f64(est->results(), "tau_density");
  const auto& edges = f64(est->results(), "tau_edges");
  double integral = 0.0;
  for (std::size_t b = 0; b < d.size(); ++b) integral += d[b] * (edges[b + 1] - edges[b]);
  const double under = double(find_array(est->results(), "underflow").i64[0]);
  const double over = double(find_array(est->results(), "overflow").i64[0]);
  EXPECT_NEAR(integral + (under + over) / n_flights, 1.0, 1e-12);
  EXPECT_NEAR(f64(est->results(), "tau_survival")[0], 1.0 - under / n_flights, 1e-15);
  std::printf(
      "%.0f collisions, %.0f flights: <tau> = %.5f (N T/(2C) %.5f), <l> = %.4f +- %.4f "
      "(Enskog %.4f, %+.2f%%), P(tau > <tau>) = %.4f (exponential: %.4f)\n",
      C, n_flights, mft, 200.0 * T / (2.0 * C), l, l_err, l_enskog, 100.0 * (l / l_enskog - 1.0), above,
      std::exp(-1.0));
  EXPECT_GT(l_err, 0.0);
  EXPECT_NEAR(l, l_enskog, 3.0 * l_err + 0.015 * l_enskog);
  // Close to exponential at low density: stated tolerance 0.03 (measured
  // 0.3635 against e^-1 = 0.3679 with seed 21).
  EXPECT_NEAR(above, std::exp(-1.0), 0.03);
  EXPECT_EQ(find_array(est->results(), "mean_free_path_converged").i64[0], 1);
}

// --- framework ---------------------------------------------------------------------

// Two halves of one run (the second estimator attached where the first was
// detached) merged equal one pass, flights open at the cut included: with
// every flight kept, and with a sample of 400 of the ~5600 (raw_cap = 400),
// where the merge must pick the same 400 as the one pass.
TEST(FreeTimes, MergedHalvesEqualOnePass) {
  const Scene s = small_chute(3);
  for (const char* cap : {"1000000", "400"}) {
    SCOPED_TRACE(std::string("raw_cap = ") + cap);
    const Options o{{"window", "0.25"}, {"raw_cap", cap}};
    Engine e1(s);
    e1.run({.collisions = 20000});
    Engine e2(s);
    e2.run({.collisions = 20000});
    auto whole = make_estimator("free-times", s, o);
    e1.attach(whole.get());
    e1.run({.duration = 1.7});
    auto a = make_estimator("free-times", s, o), b = make_estimator("free-times", s, o);
    e2.attach(a.get());
    e2.run({.duration = 0.6});
    e2.detach_all();
    e2.attach(b.get());
    e2.run({.duration = 1.1});
    const std::int64_t fa = ivalue(*a, "flights"), fb = ivalue(*b, "flights");
    // Through files: the merge of what two runs wrote.
    write_results(tmp("a"), {a.get()});
    write_results(tmp("b"), {b.get()});
    ResultsFile ra = read_results(tmp("a")), rb = read_results(tmp("b"));
    a->merge(*b);
    ra.estimators[0]->merge(*rb.estimators[0]);
    const std::int64_t fw = ivalue(*whole, "flights");
    EXPECT_LT(fa + fb, fw);  // the flights across the cut: only the join sees them
    const std::vector<NamedArray> sw = whole->state();
    if (std::string(cap) == "400") {
      ASSERT_EQ(f64(sw, "raw_time").size(), 400u);
      EXPECT_GT(i64(sw, "raw_dropped")[0], 4000);
    }
    for (Estimator* m : {a.get(), ra.estimators[0].get()}) {
      EXPECT_EQ(ivalue(*m, "flights"), fw);
      const std::vector<NamedArray> sm = m->state();
      for (const char* h : {"tau_hist", "path_hist", "chord_hist", "out_of_range", "completed", "censored_escapes"}) {
        EXPECT_EQ(f64(sm, h), f64(sw, h)) << h;  // counts: bit-equal
      }
      for (const char* r : {"raw_key", "raw_censored", "raw_grain", "raw_window", "raw_open", "raw_seen", "raw_flights",
                            "raw_dropped", "open_state", "open_life"}) {
        EXPECT_EQ(i64(sm, r), i64(sw, r)) << r;
      }
      EXPECT_EQ(f64(sm, "raw_time"), f64(sw, "raw_time"));  // differences of the same times
      const auto& pm = f64(sm, "raw_path");
      const auto& pw = f64(sw, "raw_path");
      ASSERT_EQ(pm.size(), pw.size());
      for (std::size_t k = 0; k < pm.size(); ++k) EXPECT_NEAR(pm[k], pw[k], 1e-12 * pw[k]) << k;  // split arcs
      EXPECT_NEAR(value(*m, "mean_free_path"), value(*whole, "mean_free_path"), 1e-13);
    }
  }
  std::filesystem::remove(tmp("a"));
  std::filesystem::remove(tmp("b"));
}

// Replicas: the union of the samples, life ids kept distinct; with a cap, the
// merged sample is the raw_cap smallest keys of both replicas' flights
// (selected here from uncapped runs of the same replicas).
TEST(FreeTimes, ReplicasMergeAsTheSampleOfTheUnion) {
  std::vector<std::unique_ptr<Estimator>> est, capped;
  for (std::uint64_t seed : {3u, 4u}) {
    const Scene s = small_chute(seed);
    Engine e(s);
    e.run({.collisions = 20000});
    est.push_back(make_estimator("free-times", s, {{"window", "0.25"}}));
    capped.push_back(make_estimator("free-times", s, {{"window", "0.25"}, {"raw_cap", "300"}}));
    e.attach(est.back().get());
    e.attach(capped.back().get());
    e.run({.duration = 0.5});
    e.detach_all();
  }
  const std::vector<NamedArray> s0 = est[0]->state(), s1 = est[1]->state();
  const std::int64_t f0 = ivalue(*est[0], "flights"), f1 = ivalue(*est[1], "flights");
  est[0]->merge(*est[1]);
  const std::vector<NamedArray> m = est[0]->state();
  EXPECT_EQ(ivalue(*est[0], "flights"), f0 + f1);
  EXPECT_EQ(f64(m, "raw_time").size(), f64(s0, "raw_time").size() + f64(s1, "raw_time").size());
  EXPECT_EQ(i64(m, "raw_flights")[0], i64(s0, "raw_flights")[0] + i64(s1, "raw_flights")[0]);
  const auto& g0 = i64(s0, "raw_grain");
  const auto& g1 = i64(s1, "raw_grain");
  const auto& gm = i64(m, "raw_grain");
  std::set<std::int64_t> ids0(g0.begin(), g0.end()), ids1, idsm(gm.begin(), gm.end());
  for (std::int64_t g : g1) ids1.insert(g);
  EXPECT_EQ(idsm.size(), ids0.size() + ids1.size());  // no id shared between the replicas
  // Capped: the 300 smallest keys of the union (the second replica's open
  // flights censored at its end, the first's still open).
  std::vector<std::uint64_t> all = keys(s0), k1 = keys(s1);
  all.insert(all.end(), k1.begin(), k1.end());
  std::sort(all.begin(), all.end());
  all.resize(300);
  capped[0]->merge(*capped[1]);
  const std::vector<NamedArray> mc = capped[0]->state();
  std::vector<std::uint64_t> got = keys(mc);
  std::sort(got.begin(), got.end());
  EXPECT_EQ(got, all);
  EXPECT_EQ(i64(mc, "raw_dropped")[0], i64(m, "raw_flights")[0] - 300);
}

TEST(FreeTimes, ResetForgetsRawValues) {
  const Scene s = small_chute(3);
  Engine e(s);
  e.run({.collisions = 20000});
  auto est = make_estimator("free-times", s, {{"window", "0.25"}});
  e.attach(est.get());
  e.run({.duration = 0.3});
  EXPECT_GT(ivalue(*est, "flights"), 0);
  est->reset();
  const std::vector<NamedArray> st = est->state();
  EXPECT_EQ(f64(st, "raw_time").size(), 0u);  // no flight has begun since the reset
  EXPECT_EQ(i64(st, "raw_dropped")[0], 0);
  EXPECT_EQ(ivalue(*est, "flights"), 0);
  e.run({.duration = 0.3});
  EXPECT_GT(ivalue(*est, "flights"), 0);
}

TEST(FreeTimes, CapKeepsTheSmallestKeysAndAttribution) {
  const Scene s = small_chute(3);
  Engine e(s);
  e.run({.collisions = 20000});
  const Options base{{"window", "0.25"}};
  Options capped = base, none = base, centre = base, centre_end = base;
  capped["raw_cap"] = "100";
  none["raw_cap"] = "0";
  centre["region"] = "-5,5,10,40";  // the paper: near the centre of the column
  centre_end["region"] = "-5,5,10,40";
  centre_end["attribute"] = "end";
  auto all = make_estimator("free-times", s, base), cap = make_estimator("free-times", s, capped),
       nil = make_estimator("free-times", s, none), ctr = make_estimator("free-times", s, centre),
       ctr_end = make_estimator("free-times", s, centre_end);
  EstimatorSet set;  // shared kinematics: each estimator sees the same events
  for (auto* p : {&all, &cap, &nil, &ctr, &ctr_end}) set.add(std::move(*p));
  e.attach(&set);
  e.run({.duration = 0.5});
  const std::vector<NamedArray> sa = set[0].state(), sc = set[1].state(), sn = set[2].state();
  const auto& ta = f64(sa, "raw_time");
  // Cap: the 100 entries of the full list with the smallest keys (unsigned),
  // the same values; the rest counted.
  ASSERT_EQ(f64(sc, "raw_time").size(), 100u);
  const std::vector<std::uint64_t> ka = keys(sa), kc = keys(sc);
  std::vector<std::size_t> idx(ka.size());
  for (std::size_t k = 0; k < idx.size(); ++k) idx[k] = k;
  std::sort(idx.begin(), idx.end(), [&](std::size_t x, std::size_t y) { return ka[x] < ka[y]; });
  std::set<std::uint64_t> smallest;
  std::multiset<double> tau_smallest;
  for (std::size_t k = 0; k < 100; ++k) smallest.insert(ka[idx[k]]), tau_smallest.insert(ta[idx[k]]);
  EXPECT_EQ(std::set<std::uint64_t>(kc.begin(), kc.end()), smallest);
  const auto& tc = f64(sc, "raw_time");
  EXPECT_EQ(std::multiset<double>(tc.begin(), tc.end()), tau_smallest);
  EXPECT_EQ(i64(sc, "raw_dropped")[0], std::int64_t(ta.size()) - 100);
  EXPECT_EQ(i64(sc, "raw_flights")[0], std::int64_t(ta.size()));
  EXPECT_EQ(std::set<std::uint64_t>(ka.begin(), ka.end()).size(), ka.size());  // keys distinct
  // raw_cap = 0: nothing kept, everything counted.
  EXPECT_EQ(f64(sn, "raw_time").size(), 0u);
  EXPECT_EQ(i64(sn, "raw_dropped")[0], std::int64_t(ta.size()));
  // Histograms do not depend on the raw options.
  EXPECT_EQ(f64(sa, "tau_hist"), f64(sc, "tau_hist"));
  // Region: fewer flights, and start / end attribution differ.
  const std::int64_t fa = ivalue(set[0], "flights"), fc = ivalue(set[3], "flights"), fe = ivalue(set[4], "flights");
  EXPECT_GT(fc, 0);
  EXPECT_LT(fc, fa / 2);
  // The two attributions count different flights (a flight that starts in
  // the region and ends outside is in one only): their histograms differ,
  // even where their totals happen to agree.
  EXPECT_NE(f64(set[3].state(), "tau_hist"), f64(set[4].state(), "tau_hist"));
  EXPECT_NEAR(double(fc), double(fe), 0.1 * fc);  // a steady column: as many flights start as end there
  std::printf("flights: all %lld, centre by start %lld, by end %lld\n", (long long)fa, (long long)fc, (long long)fe);
}

// The sample is spread over the whole run: the kept flights fall in the
// run's windows in proportion to all flights there. 1500 of the ~1.5e4
// flights of 4 time units, 8 groups of 2 windows. For a uniform sample the
// count in group g is hypergeometric, mean k N_g / N, variance
// k p_g (1 - p_g) (N - k) / (N - 1); tolerances: every group within 4 sigma,
// and chi^2 = sum (n_g - m_g)^2 / m_g below 24.3 (7 degrees of freedom,
// p = 0.001). (The first-flights rule this replaces kept every entry in the
// first group.)
TEST(FreeTimes, SampleIsUniformOverTheRun) {
  const Scene s = small_chute(11);
  Engine e(s);
  e.run({.collisions = 20000});
  EstimatorSet set;
  set.add(make_estimator("free-times", s, {{"window", "0.25"}}));
  set.add(make_estimator("free-times", s, {{"window", "0.25"}, {"raw_cap", "1500"}}));
  e.attach(&set);
  const std::int64_t w0 = window_of(e.time(), 0.0, 0.25);
  e.run({.duration = 4.0});
  const std::vector<NamedArray> sa = set[0].state(), ss = set[1].state();
  const auto& wa = i64(sa, "raw_window");
  const auto& ws = i64(ss, "raw_window");
  const double N = double(wa.size()), k = double(ws.size());
  ASSERT_EQ(k, 1500.0);
  ASSERT_GT(N, 10.0 * k);  // the sample a small part of the run (k / N enters the variance below)
  const auto group = [&](std::int64_t w) { return std::clamp<std::int64_t>((w - w0) / 2, 0, 7); };
  std::vector<double> all(8), kept(8);
  for (std::int64_t w : wa) all[std::size_t(group(w))] += 1.0;
  for (std::int64_t w : ws) kept[std::size_t(group(w))] += 1.0;
  double chi2 = 0.0;
  for (std::size_t g = 0; g < 8; ++g) {
    const double p = all[g] / N, mean = k * p, sd = std::sqrt(k * p * (1.0 - p) * (N - k) / (N - 1.0));
    std::printf("group %zu: %.0f of %.0f flights kept (expected %.1f +- %.1f)\n", g, kept[g], all[g], mean, sd);
    EXPECT_GT(all[g], 1000.0) << g;
    EXPECT_NEAR(kept[g], mean, 4.0 * sd) << g;
    chi2 += (kept[g] - mean) * (kept[g] - mean) / mean;
  }
  std::printf("chi2 = %.2f (7 dof)\n", chi2);
  EXPECT_LT(chi2, 24.3);
  // Completed and censored alike: the censored fraction of the sample is
  // the run's, within 4 sigma of the hypergeometric spread.
  const auto& ca = i64(sa, "raw_censored");
  const auto& cs = i64(ss, "raw_censored");
  const double pc = double(std::count(ca.begin(), ca.end(), 1)) / N;
  const double nc = double(std::count(cs.begin(), cs.end(), 1));
  EXPECT_NEAR(nc, k * pc, 4.0 * std::sqrt(k * pc * (1.0 - pc) * (N - k) / (N - 1.0)) + 1.0);
}

TEST(FreeTimes, OptionsRoundTripAndErrors) {
  const Scene s = small_chute(3);
  const Options o{{"bins_per_decade", "7"}, {"tau_range", "1e-5,10"}, {"raw_cap", "5"}, {"attribute", "end"}};
  auto a = make_estimator("free-times", s, o);
  EXPECT_EQ(a->grid().nx, 1);  // default cells 1,1
  EXPECT_EQ(a->grid().ny, 1);
  auto b = make_estimator("free-times", s, a->options());
  EXPECT_EQ(a->options(), b->options());
  EXPECT_NO_THROW(a->merge(*b));
  EXPECT_EQ(find_array(a->results(), "tau_edges").size(), 43u);  // 6 decades x 7 bins + 1
  const auto expect_message = [&](const Options& bad, const std::string& text) {
    expect_config_error("free-times", s, bad, text);
  };
  expect_message({{"bins_per_decade", "0"}}, "free-times: bins_per_decade = 0: must be an integer in [1, 10000]");
  expect_message({{"tau_range", "1,0.5"}},
                 "free-times: tau_range = 1,0.5: must be two numbers lo,hi with 0 < lo < hi (time)");
  expect_message({{"path_range", "0,1"}}, "free-times: path_range = 0,1: must be two numbers");
  expect_message({{"raw_cap", "-1"}}, "free-times: raw_cap = -1: must be an integer in [0, 1e9]");
  expect_message({{"raw_stride", "400"}},
                 "free-times: raw_stride = 400: no longer an option: the raw values are a uniform sample of the whole "
                 "run's flights");
  expect_message({{"attribute", "middle"}}, "free-times: attribute = middle: must be start or end");
  expect_message({{"bogus", "1"}}, "free-times: bogus = 1: unknown option");
  Options other = o;
  other["raw_cap"] = "6";
  EXPECT_THROW(a->merge(*make_estimator("free-times", s, other)), MergeError);
}

// A stored state whose raw values do not match its own bookkeeping, or that
// has no sample keys (written before the raw values were a sample), is
// refused with a message naming the array.
TEST(FreeTimes, InconsistentStoredSampleIsRefused) {
  const Scene s = small_chute(3);
  Engine e(s);
  e.run({.collisions = 20000});
  auto est = make_estimator("free-times", s, {{"window", "0.25"}, {"raw_cap", "200"}});
  e.attach(est.get());
  e.run({.duration = 0.5});
  e.detach_all();
  const std::vector<NamedArray> st = est->state();
  auto fresh = make_estimator("free-times", s, {{"window", "0.25"}, {"raw_cap", "200"}});
  EXPECT_NO_THROW(fresh->load_state(st));
  EXPECT_EQ(fresh->state().size(), st.size());
  const auto refused = [&](std::vector<NamedArray> bad, const std::string& text) {
    auto f = make_estimator("free-times", s, {{"window", "0.25"}, {"raw_cap", "200"}});
    try {
      f->load_state(bad);
      ADD_FAILURE() << "accepted: " << text;
    } catch (const std::invalid_argument& ex) {
      EXPECT_NE(std::string(ex.what()).find(text), std::string::npos) << ex.what();
    }
  };
  std::vector<NamedArray> no_key;
  for (const NamedArray& a : st)
    if (a.name != "raw_key") no_key.push_back(a);
  refused(no_key, "no raw_key array");
  std::vector<NamedArray> bad_dropped = st;
  for (NamedArray& a : bad_dropped)
    if (a.name == "raw_dropped") a.i64[0] += 1;
  refused(bad_dropped, "raw_dropped");
}

}  // namespace
