// The resting-grain tests' pile (tests/rest_test.cpp, tests/rest_observer_test.cpp):
// 60 slowly moving grains in a loose triangular packing of pitch 2.2 on the
// floor of a box 20 wide.
#pragma once

#include <cmath>
#include <vector>

#include "granular/scene.hpp"

namespace granular::test {

// A closed box 20 wide and `height` high with resting grains on (rest.enabled),
// for `grains` grains.
inline Scene pile_box(double height, int grains) {
  Scene s;
  s.domain = DomainKind::kBox;
  s.sieve = false;
  s.width = 20;
  s.height = height;
  s.grains = grains;
  s.collapse_model = CollapseModel::kTC;
  s.rest = true;
  return s;
}

// The 60 grains of the pile. Diameters 1.9 to 2.02 unless `monodisperse`
// (every diameter 2): a monodisperse pile has slots exactly one diameter
// wide, where a grain falling in touches two fixed grains at zero gap.
inline std::vector<GrainState> loose_pile(bool monodisperse = false) {
  std::vector<GrainState> grains;
  for (int k = 0; k < 60; ++k) {
    const int row = k / 8, col = k % 8;
    grains.push_back({{-8.2 + 2.2 * col + 1.1 * (row % 2), 1.05 + 1.91 * row},
                      {0.05 * std::sin(1.0 + k), 0.05 * std::cos(2.0 + k)},
                      monodisperse ? 2.0 : 1.9 + 0.02 * (k % 7)});
  }
  return grains;
}

}  // namespace granular::test
