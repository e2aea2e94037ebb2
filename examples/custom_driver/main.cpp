// A custom driver: run a scene and measure the mean normal impact speed of
// pair collisions and the fraction of sieve hits that were reflected.
#include <granular/granular.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>

struct Impacts : granular::Observer {
  double sum_vn = 0;
  long pairs = 0, reflected = 0, floor_hits = 0;
  std::uint32_t wants() const override { return granular::kPairEvents | granular::kSieveEvents; }
  void on_pair(const granular::PairCollision& e) override {
    sum_vn += std::abs(granular::dot(e.v1_before - e.v2_before, e.q));
    ++pairs;
  }
  void on_sieve(const granular::SieveEvent& e) override {
    ++floor_hits;
    reflected += e.outcome == granular::SieveOutcome::kReflected;
  }
};

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: custom_driver SCENE.toml [COLLISIONS]\n");
    return 2;
  }
  try {
    granular::Engine engine(granular::load_scene(argv[1]));
    engine.run({.collisions = 100000});  // transient, not observed
    Impacts impacts;
    engine.attach(&impacts);
    const auto n = argc > 2 ? std::strtoull(argv[2], nullptr, 10) : 1000000ull;
    const granular::RunResult r = engine.run({.collisions = n});
    std::printf("collisions %llu, t = %.3f, <|(v1-v2).q|> = %.4f, reflected %ld of %ld floor hits\n",
                static_cast<unsigned long long>(r.collisions), r.time, impacts.sum_vn / impacts.pairs,
                impacts.reflected, impacts.floor_hits);
    return r.reason == granular::StopReason::kCollapse ? 3 : 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "custom_driver: %s\n", e.what());
    return 2;
  }
}
