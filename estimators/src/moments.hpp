// Exact time integrals of polynomial moments of the velocity along a flight
// piece v(s) = v + g s, s in [0, dt] (private helper for the estimators).
#pragma once

#include "granular/vec.hpp"

namespace granular::estimators::detail {

// int (|v|^2 / 2) v ds  (kinetic energy flux per unit mass) and
// int |v|^2 / 2 ds, for v(s) = v + g s.
struct EnergyMoments {
  double e;   // int |v|^2/2 ds
  Vec2 ev;    // int (|v|^2/2) v ds
};

inline EnergyMoments energy_moments(Vec2 v, Vec2 g, double dt) {
  // |v(s)|^2 / 2 = a + b s + c s^2 with a = |v|^2/2, b = v.g, c = |g|^2/2.
  const double a = 0.5 * dot(v, v), b = dot(v, g), c = 0.5 * dot(g, g);
  const double d1 = dt, d2 = dt * dt / 2.0, d3 = dt * dt * dt / 3.0, d4 = dt * dt * dt * dt / 4.0;
  EnergyMoments m;
  m.e = a * d1 + b * d2 + c * d3;
  // (a + b s + c s^2)(v + g s) = a v + (a g + b v) s + (b g + c v) s^2 + c g s^3
  m.ev = {a * v.x * d1 + (a * g.x + b * v.x) * d2 + (b * g.x + c * v.x) * d3 + c * g.x * d4,
          a * v.y * d1 + (a * g.y + b * v.y) * d2 + (b * g.y + c * v.y) * d3 + c * g.y * d4};
  return m;
}

}  // namespace granular::estimators::detail
