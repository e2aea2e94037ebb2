// Finite differences on the estimator grid (private helper): central
// differences inside, one-sided at the edges of a non-periodic grid, wrapped
// in a periodic one. A NaN neighbour gives NaN.
#pragma once

#include <limits>

#include "granular/estimators/grid.hpp"

namespace granular::estimators::detail {

template <class F>
double ddx(const Grid& g, int ix, int iy, F&& f) {
  const int n = g.nx;
  const double h = g.hx();
  if (n == 1) return g.periodic_x ? 0.0 : std::numeric_limits<double>::quiet_NaN();
  if (g.periodic_x) return (f((ix + 1) % n, iy) - f((ix + n - 1) % n, iy)) / (2.0 * h);
  if (ix == 0) return (f(1, iy) - f(0, iy)) / h;
  if (ix == n - 1) return (f(n - 1, iy) - f(n - 2, iy)) / h;
  return (f(ix + 1, iy) - f(ix - 1, iy)) / (2.0 * h);
}

template <class F>
double ddy(const Grid& g, int ix, int iy, F&& f) {
  const int n = g.ny;
  const double h = g.hy();
  if (n == 1) return g.periodic_y ? 0.0 : std::numeric_limits<double>::quiet_NaN();
  if (g.periodic_y) return (f(ix, (iy + 1) % n) - f(ix, (iy + n - 1) % n)) / (2.0 * h);
  if (iy == 0) return (f(ix, 1) - f(ix, 0)) / h;
  if (iy == n - 1) return (f(ix, n - 1) - f(ix, n - 2)) / h;
  return (f(ix, iy + 1) - f(ix, iy - 1)) / (2.0 * h);
}

// Faces of cell (ix, iy): left/right x-faces and bottom/top y-faces (periodic:
// the last line is line 0).
inline int left_face(const Grid& g, int ix, int iy) { return g.xface(ix, iy); }
inline int right_face(const Grid& g, int ix, int iy) {
  return g.xface(g.periodic_x && ix + 1 == g.nx ? 0 : ix + 1, iy);
}
inline int bottom_face(const Grid& g, int ix, int iy) { return g.yface(ix, iy); }
inline int top_face(const Grid& g, int ix, int iy) { return g.yface(ix, g.periodic_y && iy + 1 == g.ny ? 0 : iy + 1); }

}  // namespace granular::estimators::detail
