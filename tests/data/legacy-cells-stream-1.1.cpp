// Wrote legacy-cells-stream-1.1.h5 (not built with the project): a stream
// with keyframes in the middle, by the engine and io layer of commit 5eb275e
// (stream format 1.1: states with the dense cell lists cell_n / cell_m and a
// checksum). Built against that commit's headers and libraries:
//   g++ -std=c++20 -O1 -I libgranular/include -I libgranular/io/include THIS.cpp \
//       -L ... -lgranular_io -lgranular
//   ./a.out data/scenes/chute-w50-mu0.9-p0.5.toml legacy-cells-stream-1.1.h5
#include "granular/engine.hpp"
#include "granular/scene.hpp"
#include "granular/stream.hpp"
int main(int, char** argv) {
  granular::Scene s = granular::load_scene(argv[1]);
  s.grains = 150;
  s.height = 80;
  s.inject_height = 60;
  granular::Engine e(s);
  granular::RecorderOptions o;
  o.profile = granular::StreamProfile::kMinimal;
  o.keyframe_every = 500;
  o.flush_every = 256;
  granular::Recorder rec(argv[2], e, o);
  e.attach(&rec);
  for (int k = 0; k < 3; ++k) e.run({.collisions = 500});
  rec.close();
}
