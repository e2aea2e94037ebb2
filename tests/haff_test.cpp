// Haff's law for the freely cooling granular gas (Haff, J. Fluid Mech. 134,
// 401 (1983)): a homogeneous gas of inelastic hard disks cools as
//     T(t) = T0 / (1 + t / t0)^2,   t0 = 4 / ((1 - mu^2) omega_E(T0)),
// where omega_E is the Enskog collision frequency per grain. Derivation (m = 1,
// 2-D): a Maxwellian gas loses (1 - mu^2)/4 <vn^2>_coll = (1 - mu^2) T per
// collision (the collision-weighted <vn^2> is 4T), there are N omega / 2
// collisions per unit time and E = N T, so dT/dt = -(1 - mu^2) omega T / 2 with
// omega proportional to sqrt(T). docs/validation-engine.md gives the numbers.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <numbers>
#include <vector>

#include "granular/granular.hpp"
#include "granular/testing.hpp"

namespace {

using namespace granular;
namespace gt = granular::testing;  // the validation-test helpers (docs/testing.md)

constexpr double kPi = std::numbers::pi;

// Periodic box of monodisperse disks (radius 1) holding an ncol x nrow
// triangular lattice at packing fraction eta (a^2 = 2 pi / (sqrt(3) eta)).
Scene periodic_gas(int ncol, int nrow, double eta, double mu, std::uint64_t seed) {
  Scene s;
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
  s.init = InitKind::kLattice;
  s.init_spacing = 0.5 * a * (1.0 - 1e-9);  // floor() in the lattice builder gives ncol, nrow
  s.init_temperature = 1.0;
  s.seed = seed;
  return s;
}

// Enskog collision frequency per grain of hard disks of diameter sigma = 2 at
// packing fraction eta and temperature T (m = 1), with Henderson's contact
// value g(sigma) = (1 - 7 eta / 16) / (1 - eta)^2 (Henderson, Mol. Phys. 30,
// 971 (1975)); omega_E = g(sigma) 2 n sigma sqrt(pi T) (e.g. Gass, J. Chem.
// Phys. 54, 1898 (1971)).
double omega_enskog(double eta, double T) {
  const double sigma = 2.0;
  const double n = eta / kPi;  // eta = n pi r^2, r = 1
  const double g = (1.0 - 7.0 * eta / 16.0) / ((1.0 - eta) * (1.0 - eta));
  return g * 2.0 * n * sigma * std::sqrt(kPi * T);
}

// Records T = KE / N at every sample (m = 1, 2 d.o.f. per grain).
class Thermometer : public Observer {
 public:
  std::uint32_t wants() const override { return kSampleEvents; }
  void on_sample(const Sample& st) override {
    double e = 0;
    for (const Vec2& v : st.v) e += 0.5 * norm2(v);
    temperature.push_back(e / static_cast<double>(st.v.size()));
  }
  std::vector<double> temperature;
};

TEST(Haff, HomogeneousCoolingFollowsHaffsLaw) {
  constexpr double kEta = 0.25, kMu = 0.98;
  constexpr int kReplicas = 40, kSamples = 20;
  // Each replica: an elastic gas of N = 1000 melted from the lattice for 50
  // collisions per grain (equilibrium structure and Maxwellian velocities),
  // then the same state cooled with mu = 0.98 until t = t0, where Haff's law
  // has T = T0 / 4 (about 70 collisions per grain: 4 ln 2 / (1 - mu^2); early
  // enough that the homogeneous state has not clustered).
  std::vector<std::vector<double>> ratio(kSamples);  // T(t_k) / T_Haff(t_k), per replica
  for (int rep = 0; rep < kReplicas; ++rep) {
    const Scene elastic = periodic_gas(25, 40, kEta, 1.0, 1000 + static_cast<std::uint64_t>(rep));
    Engine melt(elastic);
    melt.run({.collisions = 25 * melt.grains()});
    const Snapshot st = melt.snapshot();
    std::vector<GrainState> grains(st.r.size());
    for (std::size_t i = 0; i < grains.size(); ++i) grains[i] = {st.r[i], st.v[i], 2.0 * st.radius[i]};

    Scene cold = elastic;
    cold.mu = kMu;
    cold.mu_wall = kMu;
    Engine e(cold, grains);
    const double n = static_cast<double>(e.grains());
    const double t_init = e.kinetic_energy() / n;
    const double t0 = 4.0 / ((1.0 - kMu * kMu) * omega_enskog(kEta, t_init));
    Thermometer th;
    e.attach(&th);
    const double dt = t0 / kSamples;
    e.set_sample_interval(dt);
    const RunResult res = e.run({.duration = t0 + 0.5 * dt});
    ASSERT_EQ(res.reason, StopReason::kTime);
    ASSERT_EQ(th.temperature.size(), static_cast<std::size_t>(kSamples));
    for (int k = 0; k < kSamples; ++k) {
      const double t = (k + 1) * dt;
      const double haff = t_init / ((1.0 + t / t0) * (1.0 + t / t0));
      ratio[k].push_back(th.temperature[k] / haff);
    }
  }
  // Replicas are independent: the error of the mean ratio is the replica
  // standard deviation / sqrt(replicas) (gt::replica_mean).
  for (int k = 0; k < kSamples; ++k) {
    const gt::Measurement m = gt::replica_mean(ratio[k], "T/T_Haff");
    // Systematic allowance 1%: Haff's law with Enskog's omega_E is the
    // leading-order theory of the homogeneous cooling state, and its known
    // corrections grow with (1 - mu) and with t:
    //  - the non-Gaussian a2 = -0.009 at mu = 0.98 in 2-D changes the cooling
    //    rate by 3 a2 / 16 = -0.17% (van Noije & Ernst, Granular Matter 1, 57
    //    (1998));
    //  - Henderson's g(sigma) and Enskog's omega_E: the elastic gas's measured
    //    collision rate is within ~0.15% of omega_E at N = 1000
    //    (elastic_gas_test);
    //  - long-wavelength shear modes are undamped by inelasticity, so their
    //    kinetic energy decays more slowly than T, and velocity correlations
    //    lower the collisional dissipation (Brito & Ernst, Europhys. Lett. 43,
    //    497 (1998)): the total KE / N cools more slowly than Haff's law, by
    //    about 1% at t = t0 here (0.5% at mu = 0.99; half of it goes when the
    //    local flow velocity is subtracted; docs/validation-engine.md).
    // A cooling-rate error delta moves T(t0) by about -delta, so a wrong
    // dissipation (e.g. a wrong restitution) of more than ~2% fails.
    // The band is 3 sigma + 0.01 (Tolerance::allowance).
    const gt::Comparison c = gt::compare(m, {1.0, 0.0, "Haff"}, gt::Tolerance{.n_sigma = 3.0, .allowance = 0.01});
    std::printf("t/t0 = %.2f: %s\n", (k + 1.0) / kSamples, c.message.c_str());
    EXPECT_TRUE(c.pass) << "at t/t0 = " << (k + 1.0) / kSamples << ": " << c.message;
  }
}

}  // namespace
