// Physics validation of the event engine on the elastic (mu = 1) hard-disk
// gas in a periodic box, where equilibrium statistical mechanics gives exact
// or well-tested answers:
//   - total energy conserved over 10^7 collisions (relative 1e-10),
//   - no overlap ever (every collision at contact, every sampled state legal),
//   - Maxwell-Boltzmann velocities emerge from a non-Gaussian start,
//   - collisional-virial pressure against Henderson's equation of state,
//   - collision frequency against Enskog theory,
// and the extremes (mu -> 1, mu = 0.5 with and without a collapse model) run
// to their limit or report collapse, never hang. docs/validation-engine.md
// gives the measured numbers.
#include <gsl/gsl_cdf.h>
#include <gsl/gsl_statistics_double.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <numbers>
#include <ostream>
#include <random>
#include <span>
#include <string>
#include <vector>

#include "granular/granular.hpp"
#include "granular/testing.hpp"

namespace {

using namespace granular;
namespace gt = granular::testing;  // the validation-test helpers (docs/testing.md)

constexpr double kPi = std::numbers::pi;

// A periodic box of monodisperse disks (radius 1, diameter 2) holding an
// ncol x nrow triangular lattice at packing fraction eta: the lattice
// constant a follows from N pi / (W H) = eta with W = ncol a and
// H = nrow a sqrt(3)/2, i.e. a^2 = 2 pi / (sqrt(3) eta), independent of N.
Scene periodic_gas(int ncol, int nrow, double eta, double mu, std::uint64_t seed) {
  Scene s;
  s.name = "periodic gas";
  s.domain = DomainKind::kPeriodic;
  s.sieve = false;
  s.gravity = {0.0, 0.0};
  s.grains = ncol * nrow;
  s.eps_d = 0.0;
  s.mu = mu;
  s.mu_wall = mu;
  s.collapse_model = CollapseModel::kNone;
  const double a = std::sqrt(2.0 * kPi / (std::sqrt(3.0) * eta));
  s.width = ncol * a;
  s.height = nrow * a * std::sqrt(3.0) / 2.0;
  // A hair below a, so that floor(W / a) and floor(H / (a sqrt(3)/2)) in the
  // lattice builder give exactly ncol and nrow (it then stretches to tile).
  s.init = InitKind::kLattice;
  s.init_spacing = 0.5 * a * (1.0 - 1e-9);
  s.init_temperature = 1.0;
  s.seed = seed;
  return s;
}

// Minimum-image separation in a periodic box.
Vec2 min_image(Vec2 d, const Scene& s) {
  d.x -= s.width * std::round(d.x / s.width);
  d.y -= s.height * std::round(d.y / s.height);
  return d;
}

// Smallest centre distance over all pairs divided by the sum of radii (O(N^2)).
double min_contact_ratio(const Sample& st, const Scene& s) {
  double worst = std::numeric_limits<double>::infinity();
  const std::size_t n = st.r.size();
  for (std::size_t i = 0; i < n; ++i) {
    for (std::size_t j = i + 1; j < n; ++j) {
      const Vec2 d = min_image(st.r[j] - st.r[i], s);
      worst = std::min(worst, norm(d) / (st.radius[i] + st.radius[j]));
    }
  }
  return worst;
}

double kinetic(std::span<const Vec2> v) {
  double e = 0;
  for (const Vec2& u : v) e += 0.5 * norm2(u);
  return e;
}

// Runs the engine for `per_grain` collisions per grain (= per_grain N / 2
// pair collisions): melts the lattice and forgets the initial velocities.
void melt(Engine& e, double per_grain) {
  e.run({.collisions = static_cast<std::uint64_t>(per_grain * static_cast<double>(e.grains()) / 2.0)});
}

// Time from now to the first sample of interval tau: samples fall on absolute
// multiples of the interval (Engine::set_sample_interval).
double to_first_sample(const Engine& e, double tau) { return (std::floor(e.time() / tau) + 1.0) * tau - e.time(); }

// ---------------------------------------------------------------------------
// Energy conservation and overlaps.

// Checks every pair collision (contact distance) and every sample (energy,
// all-pairs overlap).
class Guard : public Observer {
 public:
  std::uint32_t wants() const override { return kPairEvents | kSampleEvents; }
  void on_attach(const Scene& s, const Sample& st) override {
    scene_ = s;
    e0_ = kinetic(st.v);
  }
  void on_pair(const PairCollision& c) override {
    // Monodisperse, diameter 2: contact distance 2, checked relative to a diameter.
    worst_contact_ = std::max(worst_contact_, std::abs(c.distance - 2.0) / 2.0);
    ++pairs_;
  }
  void on_sample(const Sample& st) override {
    ++samples_;
    worst_energy_ = std::max(worst_energy_, std::abs(kinetic(st.v) - e0_) / e0_);
    min_ratio_ = std::min(min_ratio_, min_contact_ratio(st, scene_));
  }
  Scene scene_;
  double e0_ = 0;
  double worst_contact_ = 0, worst_energy_ = 0;
  double min_ratio_ = std::numeric_limits<double>::infinity();
  std::uint64_t pairs_ = 0, samples_ = 0;
};

TEST(ElasticGas, EnergyConservedAndNoOverlapOver1e7Collisions) {
  // N = 1000 (25 x 40 lattice), eta = 0.5.
  const Scene s = periodic_gas(25, 40, 0.5, 1.0, 11);
  Engine e(s);
  ASSERT_EQ(e.grains(), 1000u);
  EXPECT_NEAR(e.packing_fraction(), 0.5, 1e-12);
  Guard guard;
  e.attach(&guard);
  const double e0 = e.kinetic_energy();
  // ~1760 collisions per unit time at eta = 0.5, T = 1 (Enskog): 10^7
  // collisions take t ~ 5700; one sample every 40 gives ~140 samples.
  e.set_sample_interval(40.0);
  const RunResult res = e.run({.collisions = 10'000'000});
  ASSERT_EQ(res.reason, StopReason::kCollisions);
  ASSERT_EQ(guard.pairs_, 10'000'000u);
  ASSERT_GE(guard.samples_, 100u);
  const double drift = std::abs(e.kinetic_energy() - e0) / e0;
  std::printf("energy drift %.3e, worst sampled %.3e, worst contact %.3e, min ratio - 1 = %.3e, samples %llu\n", drift,
              guard.worst_energy_, guard.worst_contact_, guard.min_ratio_ - 1.0,
              static_cast<unsigned long long>(guard.samples_));
  EXPECT_LT(drift, 1e-10);
  EXPECT_LT(guard.worst_energy_, 1e-10);
  // Elastic: (1 - mu^2)/4 = 0 exactly, nothing is dissipated.
  EXPECT_EQ(e.counters().energy_dissipated, 0.0);
  // Every collision happens at contact, to 1e-10 of a diameter.
  EXPECT_LT(guard.worst_contact_, 1e-10);
  // No sampled pair ever closer than contact (1e-10 of a diameter).
  EXPECT_GT(guard.min_ratio_, 1.0 - 1e-10);
}

// ---------------------------------------------------------------------------
// Maxwell-Boltzmann velocities.

// Collects v_x / sqrt(T) of every grain at each sample.
class VelocitySampler : public Observer {
 public:
  std::uint32_t wants() const override { return kSampleEvents; }
  void on_sample(const Sample& st) override {
    const double t = kinetic(st.v) / static_cast<double>(st.v.size());  // T = KE / N (m = 1, 2 d.o.f.)
    for (const Vec2& v : st.v) u.push_back(v.x / std::sqrt(t));
  }
  std::vector<double> u;
};

// Chi-square of samples u against N(0, s^2) over `nbins` bins equiprobable
// under the hypothesis (gt::chi_square_cdf: p = Q(chi2, nbins - 1)).
double chi_square_gaussian_p(const std::vector<double>& u, double s, int nbins) {
  std::vector<double> edges(nbins - 1);
  for (int k = 1; k < nbins; ++k) edges[k - 1] = gsl_cdf_gaussian_Pinv(static_cast<double>(k) / nbins, s);
  const gt::GoodnessOfFit g = gt::chi_square_cdf(u, edges, [s](double x) { return gsl_cdf_gaussian_P(x, s); });
  EXPECT_EQ(g.bins, static_cast<std::size_t>(nbins));  // every bin expects >= 5: none merged
  return g.p_value;
}

TEST(ElasticGas, MaxwellBoltzmannVelocities) {
  // Start far from Maxwell-Boltzmann: every grain has the same speed sqrt(2),
  // in a random direction (pairs of opposite velocities: zero momentum). The
  // v_x distribution is then the arcsine law, not a Gaussian; the dynamics
  // alone must produce the Maxwellian.
  const Scene s = periodic_gas(25, 40, 0.3, 1.0, 5);
  const Snapshot lat = Engine(s).snapshot();
  std::vector<GrainState> grains(lat.r.size());
  std::mt19937_64 gen(12345);
  std::uniform_real_distribution<double> angle(0.0, 2.0 * kPi);
  for (std::size_t i = 0; i < grains.size(); i += 2) {
    const double a = angle(gen);
    const Vec2 v{std::sqrt(2.0) * std::cos(a), std::sqrt(2.0) * std::sin(a)};
    grains[i] = {lat.r[i], v, 2.0};
    grains[i + 1] = {lat.r[i + 1], -v, 2.0};
  }
  Engine e(s, grains);
  constexpr int kBins = 40;
  // Power check: the starting state must fail the same test.
  {
    std::vector<double> u0;
    for (const GrainState& g : grains) u0.push_back(g.v.x);  // T = 1 exactly
    const double p0 = chi_square_gaussian_p(u0, 1.0, kBins);
    EXPECT_LT(p0, 1e-6) << "the chi-square test cannot tell the arcsine start from a Gaussian";
  }
  melt(e, 50);
  VelocitySampler vs;
  e.attach(&vs);
  // Samples well separated: at eta = 0.3, T = 1 the Enskog rate is
  // omega_E = 1.20 per grain per unit time, so an interval of 10 is ~12
  // collisions per grain; velocities decorrelate in a few collisions.
  e.set_sample_interval(10.0);
  e.run({.duration = to_first_sample(e, 10.0) + 99.5 * 10.0});  // 100 samples x 1000 grains
  ASSERT_EQ(vs.u.size(), 100u * 1000u);
  const double p = chi_square_gaussian_p(vs.u, 1.0, kBins);
  // Power check: the same data must reject a Gaussian whose variance is 5%
  // too large (the test resolves a 5% error in T).
  const double p_wide = chi_square_gaussian_p(vs.u, std::sqrt(1.05), kBins);
  std::printf("MB chi-square p = %.4f (variance 5%% too large: p = %.3e)\n", p, p_wide);
  EXPECT_GT(p, 1e-3);
  EXPECT_LT(p_wide, 1e-3);
}

// ---------------------------------------------------------------------------
// Equation of state and collision frequency.

// Accumulates, per block of simulated time (block boundaries are the
// scheduled samples, which fall on absolute multiples of the interval), the
// collisional virial sum over r12 . dp and the number of collisions. What
// comes before the first sample is a partial block and is dropped.
class Virial : public Observer {
 public:
  std::uint32_t wants() const override { return kPairEvents | kSampleEvents; }
  void on_pair(const PairCollision& c) override {
    // r12 = r2 - r1 (minimum image) = distance * q; dp = m (v2' - v2), m = 1.
    virial_ += c.distance * dot(c.q, c.v2_after - c.v2_before);
    ++collisions_;
  }
  void on_sample(const Sample&) override {
    if (started_) {
      virial.push_back(virial_);
      collisions.push_back(static_cast<double>(collisions_));
    }
    started_ = true;
    virial_ = 0;
    collisions_ = 0;
  }
  std::vector<double> virial, collisions;

 private:
  bool started_ = false;
  double virial_ = 0;
  std::uint64_t collisions_ = 0;
};

struct EosCase {
  double eta;
  double block;  // [time] block duration
};
void PrintTo(const EosCase& c, std::ostream* os) { *os << "eta " << c.eta << ", blocks of " << c.block; }

class EquationOfState : public ::testing::TestWithParam<EosCase> {};

TEST_P(EquationOfState, VirialPressureAndEnskogCollisionRate) {
  const double eta = GetParam().eta;
  const double tau = GetParam().block;
  const Scene s = periodic_gas(25, 40, eta, 1.0, 21);
  Engine e(s);
  const double n_grains = static_cast<double>(e.grains());
  melt(e, 50);
  Virial vir;
  e.attach(&vir);
  e.set_sample_interval(tau);
  constexpr int kBlocks = 40;
  e.run({.duration = to_first_sample(e, tau) + (kBlocks + 0.5) * tau});
  ASSERT_EQ(vir.virial.size(), static_cast<std::size_t>(kBlocks));
  const double T = e.kinetic_energy() / n_grains;  // conserved; m = 1, 2 d.o.f.
  const double area = s.width * s.height;
  const double n = n_grains / area, sigma = 2.0;
  // Per block: Z = P A / (N T) with P A = N T + (1 / (2 tau)) sum r12 . dp
  // (2-D virial theorem for impulsive forces); per-grain collision rate
  // omega = 2 C / (N tau).
  std::vector<double> z(kBlocks), omega(kBlocks);
  for (int b = 0; b < kBlocks; ++b) {
    z[b] = 1.0 + vir.virial[b] / (2.0 * tau * n_grains * T);
    omega[b] = 2.0 * vir.collisions[b] / (n_grains * tau);
  }
  // Means of the 40 blocks with block-averaged errors (gt::block_mean).
  const gt::Measurement zm = gt::block_mean(z, "Z"), wm = gt::block_mean(omega, "omega");
  // Henderson, Mol. Phys. 30, 971 (1975), Eq. 5: Z = (1 + eta^2/8) / (1 - eta)^2.
  const double z_h = (1.0 + eta * eta / 8.0) / ((1.0 - eta) * (1.0 - eta));
  // Enskog collision frequency of hard disks (e.g. Gass, J. Chem. Phys. 54,
  // 1898 (1971)): omega_E = g(sigma) 2 n sigma sqrt(pi T / m), with the
  // contact value consistent with Henderson's Z = 1 + 2 eta g(sigma):
  // g(sigma) = (1 - 7 eta / 16) / (1 - eta)^2.
  const double g = (1.0 - 7.0 * eta / 16.0) / ((1.0 - eta) * (1.0 - eta));
  const double omega_e = g * 2.0 * n * sigma * std::sqrt(kPi * T);
  // Blocks of ~25 collisions per grain are independent: the lag-1
  // autocorrelation of the block means is printed to show it (|r1| ~ 0.2 or
  // less is noise for 40 blocks), and the blocking analysis then keeps level 0
  // (tau = 0.5 blocks) with a converged error.
  std::printf(
      "eta %.2f: Z = %.5f +- %.5f (Henderson %.5f, %+.3f%%), omega = %.5f +- %.5f (Enskog %.5f, %+.3f%%), "
      "lag-1 r %.2f / %.2f, %.0f collisions\n",
      eta, zm.value, zm.error, z_h, 100 * (zm.value / z_h - 1), wm.value, wm.error, omega_e,
      100 * (wm.value / omega_e - 1), gsl_stats_lag1_autocorrelation(z.data(), 1, z.size()),
      gsl_stats_lag1_autocorrelation(omega.data(), 1, omega.size()), wm.value * n_grains * tau * kBlocks / 2);
  std::printf("  blocking: tau_int %.2f / %.2f blocks, converged %d / %d\n", zm.tau, wm.tau, zm.converged,
              wm.converged);
  // Tolerance: max(1%, 3 standard errors). Henderson's EOS is an approximate
  // closed form: it agrees with accurate hard-disk fluid equations of state
  // to < 0.01% at eta <= 0.3 but is 0.5% high at eta = 0.5 (e.g. Liu,
  // arXiv:2010.10624 (2020), Z = (1 + eta^2/8 + eta^3/18 - 4 eta^4/21) /
  // (1 - eta)^2 gives 4.105 vs 4.125). The same contact value enters
  // omega_E, so the same accuracy applies to it.
  // The band is max(1%, 3 sigma): Tolerance::floor.
  EXPECT_TRUE(gt::within_sigma(zm, {z_h, 0.0, "Henderson"}, gt::Tolerance{.n_sigma = 3, .floor = 0.01 * z_h}));
  EXPECT_TRUE(gt::within_sigma(wm, {omega_e, 0.0, "Enskog"}, gt::Tolerance{.n_sigma = 3, .floor = 0.01 * omega_e}));
}

// Block durations: ~25 collisions per grain per block (omega_E(T = 1) = 0.27,
// 1.20, 3.51 per grain per unit time), 40 blocks: ~5e5 collisions per density.
INSTANTIATE_TEST_SUITE_P(Henderson, EquationOfState,
                         ::testing::Values(EosCase{0.1, 90.0}, EosCase{0.3, 25.0}, EosCase{0.5, 7.0}),
                         [](const auto& info) {
                           return "eta0" + std::to_string(static_cast<int>(std::lround(info.param.eta * 10)));
                         });

}  // namespace

// ---------------------------------------------------------------------------
// Extremes: restitution near 1, strong dissipation with and without a
// collapse model. Every run is bounded by an event limit, so a hang inside
// the engine shows up as a ctest timeout, and a run that loops on events
// without progress shows up as kEvents at an unchanged time.

// Runs `events` events and checks the energy bookkeeping (initial KE minus
// final KE equals the dissipation counter) and that the final state is legal.
RunResult run_checked(Engine& e, std::uint64_t events) {
  const double e0 = e.kinetic_energy();
  const double t0 = e.time();
  const RunResult res = e.run({.events = events});
  EXPECT_LE(res.events, events);
  EXPECT_GT(e.time(), t0);
  const double e1 = e.kinetic_energy();
  EXPECT_TRUE(std::isfinite(e1));
  EXPECT_NEAR(e0 - e1, e.counters().energy_dissipated, 1e-10 * e0);
  const Snapshot st = e.snapshot();
  EXPECT_GT(min_contact_ratio(st.view(), e.scene()), 1.0 - 1e-10);
  return res;
}

TEST(Extremes, RestitutionNearOne) {
  Scene s = periodic_gas(20, 20, 0.3, 0.999, 31);
  Engine e(s);
  const RunResult res = run_checked(e, 2'000'000);
  EXPECT_EQ(res.reason, StopReason::kEvents);
  EXPECT_GT(e.counters().energy_dissipated, 0.0);
}

TEST(Extremes, StrongDissipationWithTcModel) {
  Scene s = periodic_gas(20, 20, 0.6, 0.5, 32);
  s.collapse_model = CollapseModel::kTC;
  s.tc = 1e-4;
  Engine e(s);
  const RunResult res = run_checked(e, 2'000'000);
  // The TC model makes rapid re-collisions elastic: no collapse.
  EXPECT_EQ(res.reason, StopReason::kEvents) << res.message;
  EXPECT_GT(e.counters().elastic_by_model, 0u);
}

TEST(Extremes, CollapseWithoutModelIsReportedNotHung) {
  Scene s = periodic_gas(10, 10, 0.7, 0.5, 33);
  s.collapse_model = CollapseModel::kNone;
  Engine e(s);
  const std::uint64_t limit = 5'000'000;
  const RunResult res = e.run({.events = limit});
  std::printf("collapse_model none, mu = 0.5: reason %d after %llu events, t = %g: %s\n", static_cast<int>(res.reason),
              static_cast<unsigned long long>(res.events), res.time, res.message.c_str());
  ASSERT_TRUE(res.reason == StopReason::kEvents || res.reason == StopReason::kCollapse);
  EXPECT_LE(res.events, limit);
  if (res.reason == StopReason::kCollapse) {
    ASSERT_EQ(res.collapse_grains.size(), 2u);
    for (std::uint32_t id : res.collapse_grains) {
      EXPECT_LT(id, e.grains());
    }
    EXPECT_NE(res.message.find("grain " + std::to_string(res.collapse_grains[0])), std::string::npos) << res.message;
    EXPECT_NE(res.message.find("partner " + std::to_string(res.collapse_grains[1])), std::string::npos) << res.message;
    EXPECT_GT(res.collapse_rate, 1.0 / s.collapse_dt);
  }
}
