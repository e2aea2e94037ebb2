// granular — the geometry of resting grains (rest.hpp).
#include "rest.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <utility>

namespace granular::detail {

namespace {
constexpr double kInfinity = std::numeric_limits<double>::infinity();
}

double obstacle_contact_time(double px, double py, double vx, double vy, double gx, double gy, double sig,
                             double tmax) {
  const double wx = -vx, wy = -vy, hx = -0.5 * gx, hy = -0.5 * gy;
  const double sig2 = sig * sig;
  const double hn = std::hypot(hx, hy), wn = std::hypot(wx, wy), pn = std::hypot(px, py);
  // Beyond t_far the disks are further apart than sig whatever the directions.
  double t_far = kInfinity;
  if (hn > 0.0) {
    t_far = (wn + std::sqrt(wn * wn + 4.0 * hn * (pn + sig))) / (2.0 * hn);
  } else if (wn > 0.0) {
    t_far = (pn + sig) / wn;
  }
  const double t_hi = std::min(tmax, t_far);
  if (!(t_hi > 0.0)) return kInfinity;
  if (t_hi < kInfinity && pn - sig > wn * t_hi + hn * t_hi * t_hi) return kInfinity;  // cannot reach it in time
  // Measured from min(f(0), 0): a disk touching by rounding and receding is
  // pulled back by the acceleration, and its contact is when f returns to
  // where it started (f may never become positive again).
  double shift = 0.0;
  bool touching = false;
  auto f = [&](double t) {
    const double dx = px + (wx + hx * t) * t, dy = py + (wy + hy * t) * t;
    return dx * dx + dy * dy - sig2 - shift;
  };
  auto df = [&](double t) {  // f'(t) / 2 = d . d'
    const double dx = px + (wx + hx * t) * t, dy = py + (wy + hy * t) * t;
    return dx * (wx + 2.0 * hx * t) + dy * (wy + 2.0 * hy * t);
  };
  const double f0 = f(0.0), d0 = df(0.0);
  if (f0 <= 0.0) {  // touching (by rounding)
    // Approaching, or at rest relative to it with the acceleration pressing
    // in (f''(0) / 2 = |w|^2 + 2 p.h < 0): now.
    if (d0 < 0.0 || (d0 == 0.0 && wn * wn + 2.0 * (px * hx + py * hy) < 0.0)) return 0.0;
    shift = f0;
    touching = true;
  }
  // Roots of f''/2 = 6|h|^2 t^2 + 6 (w.h) t + |w|^2 + 2 p.h in (0, t_hi).
  double cut[4];
  int nc = 0;
  cut[nc++] = 0.0;
  if (hn > 0.0) {
    const double A = 6.0 * hn * hn, B = 6.0 * (wx * hx + wy * hy), C = wn * wn + 2.0 * (px * hx + py * hy);
    const double disc = B * B - 4.0 * A * C;
    if (disc > 0.0) {
      const double sq = std::sqrt(disc);
      const double q = -0.5 * (B + (B >= 0 ? sq : -sq));
      double r1 = q / A, r2 = q != 0.0 ? C / q : r1;
      if (r1 > r2) std::swap(r1, r2);
      if (r1 > 0.0 && r1 < t_hi) cut[nc++] = r1;
      if (r2 > 0.0 && r2 < t_hi && r2 != r1) cut[nc++] = r2;
    }
  }
  cut[nc++] = t_hi;
  // Roots of f' on each piece where f' is monotone: the critical points of f.
  // Without a finite horizon (no acceleration) f is quadratic: f' has at most
  // one root, and beyond it f grows.
  double crit[6];
  int nk = 0;
  crit[nk++] = 0.0;
  for (int k = 0; k + 1 < nc; ++k) {
    double lo = cut[k], hi = cut[k + 1];
    if (hi == kInfinity) hi = t_far < kInfinity ? t_far : std::max(1.0, 2.0 * (pn + sig) / std::max(wn, 1e-300));
    double flo = df(lo);
    const double fhi = df(hi);
    if ((flo < 0.0) == (fhi < 0.0)) continue;
    for (int it = 0; it < 2100; ++it) {
      const double mid = 0.5 * (lo + hi);
      if (mid <= lo || mid >= hi) break;
      const double fm = df(mid);
      if ((fm < 0.0) == (flo < 0.0)) {
        lo = mid;
        flo = fm;
      } else {
        hi = mid;
      }
    }
    if (hi > crit[nk - 1]) crit[nk++] = hi;
  }
  crit[nk++] = t_hi;
  // Touching and receding so slowly that the rise of f before it turns back
  // is below rounding (f at its first maximum not above f(0)): the contact is
  // that turning point (a grain sliding along the obstacle, pressed in).
  if (touching && nk > 2 && !(f(crit[1]) > 0.0)) return crit[1];
  // The first monotone piece of f that falls through 0.
  for (int k = 0; k + 1 < nk; ++k) {
    double lo = crit[k], hi = crit[k + 1];
    if (hi == kInfinity) return kInfinity;  // f grows beyond its last critical point
    if (!(f(lo) > 0.0) || f(hi) > 0.0) continue;
    for (int it = 0; it < 2100; ++it) {
      const double mid = 0.5 * (lo + hi);
      if (mid <= lo || mid >= hi) break;
      if (f(mid) > 0.0) {
        lo = mid;
      } else {
        hi = mid;
      }
    }
    return lo;
  }
  return kInfinity;
}

SupportCone::SupportCone(double ux_, double uy_) : ux(ux_), uy(uy_), pos(kInfinity), neg(-kInfinity) {}

void SupportCone::add(double nx, double ny) {
  const double theta = std::atan2(ux * ny - uy * nx, nx * ux + ny * uy);
  if (std::abs(theta) <= kFlat) {
    along = true;
  } else if (theta > 0) {
    pos = std::min(pos, theta);
  } else {
    neg = std::max(neg, theta);
  }
}

bool SupportCone::holds() const { return along || pos - neg < std::numbers::pi - kFlat; }

}  // namespace granular::detail
