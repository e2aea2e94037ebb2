// The energy drift of a closed elastic gas over a long run, under each impulse
// rule (docs/physics.md, "Rounding in the collision rule"; docs/extremes.md,
// the 1e8-collision row). 100 grains of the shipped periodic-elastic scene in
// a 28 x 28 box (eta = 0.4); prints the relative drift of the kinetic energy
// after every 1e7 collisions.
//
//   build/bench/granular_energy_drift RULE CHUNKS   (RULE 1: along d, 0: along q)
#include <cstdio>
#include <cstdlib>
#include <string>

#include "granular/granular.hpp"

int main(int argc, char** argv) {
  using namespace granular;
  if (argc != 3) {
    std::fprintf(stderr, "usage: %s RULE CHUNKS  (RULE 1: impulse along d, 0: along the unit normal)\n", argv[0]);
    return 2;
  }
  Scene s = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/periodic-elastic.toml");
  s.grains = 100;
  s.width = 28.0;
  s.height = 28.0;
  EngineState st = Engine(s).capture_state();
  st.impulse_rule = std::strtoull(argv[1], nullptr, 10);
  Engine e = Engine::restore(s, st, "energy_drift");
  const double k0 = e.kinetic_energy();
  const long chunks = std::atol(argv[2]);
  for (long c = 1; c <= chunks; ++c) {
    e.run({.collisions = 10'000'000});
    std::printf("rule %s, %ld e7 collisions: relative energy drift %.3e\n", argv[1], c, (e.kinetic_energy() - k0) / k0);
    std::fflush(stdout);
  }
  return 0;
}
