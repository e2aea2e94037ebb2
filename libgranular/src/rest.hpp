// granular — the geometry of resting grains (Scene::rest; docs/physics.md
// "Grains at rest"): the contact time of a falling disk with a fixed one, and
// the frictionless support test. Plain functions of plain numbers, used by
// the event loop (rest_impl.hpp) and tested on their own (tests/rest_test.cpp).
#pragma once

#include <cstdint>

namespace granular::detail {

// First tau in [0, tmax) at which a disk moving with velocity (vx, vy) under
// the acceleration (gx, gy) touches a fixed disk whose centre is at (px, py)
// relative to its own at tau = 0, the two touching at distance sig; +inf if
// never. The separation d(tau) = p - v tau - g tau^2 / 2 makes
// f(tau) = |d|^2 - sig^2 a quartic: its critical points (roots of the cubic
// f', isolated between the roots of the quadratic f'') split [0, tmax) into
// monotone pieces, and the contact is the first piece on which f falls from
// > 0 to <= 0, bisected to the last representable time with f > 0 (so the
// predicted contact never overlaps). Already touching (f(0) <= 0, by
// rounding) and approaching, or at rest and pressed in by the acceleration:
// 0. Touching and receding: when f comes back to f(0).
double obstacle_contact_time(double px, double py, double vx, double vy, double gx, double gy, double sig, double tmax);

// Frictionless support: can contact forces f_c >= 0 along the unit normals
// n_c (from each support to the grain) balance a weight along -u (u the unit
// upward direction)? True when some normal lies along u (within kFlat
// radians), or the nearest normals on either side of u are less than pi
// apart (u then lies strictly inside their cone).
struct SupportCone {
  double ux = 0, uy = 1;
  static constexpr double kFlat = 1e-12;
  bool along = false;
  double pos, neg;  // smallest angle from u counter-clockwise, largest clockwise (negative)
  SupportCone(double ux_, double uy_);
  void add(double nx, double ny);
  bool holds() const;
};

}  // namespace granular::detail
