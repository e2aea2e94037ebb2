// Two validation tests a user writes with granular/testing.hpp:
//   - the sieve reflects a fraction p of the floor hits: counted per time
//     window by an observer, the fraction is a ratio of sums whose error comes
//     from block averaging over the windows (ratio_mean);
//   - the elastic gas's velocities are Maxwellian: a Kolmogorov-Smirnov test
//     of v_x / sqrt(T) against N(0, 1).
#include <granular/granular.hpp>
#include <granular/testing.hpp>

#include <cmath>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

namespace {

using namespace granular;
namespace gt = granular::testing;

// Floor hits and reflections per window of simulated time.
struct SieveCounter : Observer {
  double window = 0.1;  // [time]: ~14 floor hits per window, ~25 windows
  std::map<long, double> hits, reflected;
  std::uint32_t wants() const override { return kSieveEvents; }
  void on_sieve(const SieveEvent& e) override {
    const long k = static_cast<long>(std::floor(e.time / window));
    hits[k] += 1;
    if (e.outcome == SieveOutcome::kReflected) reflected[k] += 1;
  }
};

TEST(Sieve, ReflectsTheFractionP) {
  const Scene scene = load_scene(std::string(SCENE_DIR) + "/chute-w50-mu0.9-p0.5.toml");
  Engine engine(scene);
  engine.run({.collisions = 500'000});  // the column falls onto the floor
  SieveCounter count;
  engine.attach(&count);
  engine.run({.collisions = 1'000'000});
  std::vector<double> a, b;  // one entry per window, empty windows included
  for (long k = count.hits.begin()->first; k <= count.hits.rbegin()->first; ++k) {
    a.push_back(count.reflected.count(k) ? count.reflected[k] : 0.0);
    b.push_back(count.hits.count(k) ? count.hits[k] : 0.0);
  }
  const gt::Measurement f = gt::ratio_mean(a, b, "reflected fraction");
  // Reference: the scene's p, exact (each hit is a Bernoulli(p) draw).
  std::printf("%s\n", gt::compare(f, {scene.p, 0.0, "sieve.p"}).message.c_str());
  EXPECT_TRUE(gt::within_sigma(f, gt::Reference{scene.p, 0.0, "sieve.p"}, 3.0));
  EXPECT_THAT(f, gt::WithinSigmaOf(gt::Reference{scene.p}, 3.0));
}

// v_x / sqrt(T) of every grain at each sample, T = KE / N (m = 1).
struct Velocities : Observer {
  std::vector<double> u;
  std::uint32_t wants() const override { return kSampleEvents; }
  void on_sample(const Sample& s) override {
    double ke = 0;
    for (const Vec2& v : s.v) ke += 0.5 * norm2(v);
    const double t = ke / static_cast<double>(s.v.size());
    for (const Vec2& v : s.v) u.push_back(v.x / std::sqrt(t));
  }
};

TEST(ElasticGas, VelocitiesAreMaxwellian) {
  const Scene scene = load_scene(std::string(SCENE_DIR) + "/periodic-elastic.toml");
  Engine engine(scene);
  engine.run({.collisions = 20'000});  // 200 collisions per grain: forget the start
  Velocities v;
  engine.attach(&v);
  // Samples 20 time units (~40 collisions per grain) apart are independent.
  engine.set_sample_interval(20.0);
  engine.run({.duration = 20.0 * 25.5});
  ASSERT_GE(v.u.size(), 25u * 200u);
  const auto gauss = [](double x) { return 0.5 * std::erfc(-x / std::sqrt(2.0)); };
  EXPECT_THAT(gt::ks_test(v.u, gauss), gt::PValueAbove(1e-3));
  // Power: the same sample rejects a Gaussian whose variance is 50% too large.
  EXPECT_LT(gt::ks_test(v.u, [&](double x) { return gauss(x / std::sqrt(1.5)); }).p_value, 1e-3);
}

}  // namespace
