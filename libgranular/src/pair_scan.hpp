// granular — the pair scan's kernel: the earliest contact of grain a (at its
// local time T = a.t) with the members of one cell, as a min-reduction over
// the candidates. Shared by the event loop (engine_impl.cpp) and the
// micro-benchmarks (bench/engine_micro_bench.cpp).
//
// Per candidate b (the arithmetic of the engine's numerical conventions,
// engine_impl.cpp, operation for operation):
//   dt = T - b.t; d = b's position at T - a's; u = b's velocity at T - a's
//   (under gravity: b.x + (b.vx + 0.5 gm g dt) dt, b.vx + gm g dt, with gm the
//   partner's gravity factor: 1 for a grain in flight, 0 for a grain held at
//   rest, whose position and velocity do not follow gravity);
//   bb = d.u; c2 = |d|^2 - (a.r + b.r)^2;
//   tau = 0 for c2 <= 0 (rounding overlap, approaching), else
//   c2 / (-bb + sqrt(bb^2 - |u|^2 c2)).
// A candidate counts when it is another grain, approaching (bb < 0), and either
// overlapping or with a real root whose lower bound c2 / (-2 bb) is earlier
// than the best so far (the pruning bound; it only removes candidates that
// cannot win). The minimum is taken with ties broken by the smaller index, so
// the result does not depend on the members' order except through that bound.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "engine_core.hpp"

namespace granular::detail {

template <bool kGravity, bool kPeriodic>
struct PairScan {
  double gx = 0, gy = 0;  // gravity (used when kGravity)
  double W = 0, H = 0;    // periodic box (used when kPeriodic)
  // Per-grain gravity factors gm[j] (used when kGravity): 1 for a grain in
  // flight, 0 for one held at rest, which does not follow gravity; nullptr:
  // every grain is in flight. Kept beside the grains rather than in Grain, so
  // that scenes without resting grains do not pay for it in memory.
  const double* gm = nullptr;

  void wrap(double& dx, double& dy) const {
    if constexpr (kPeriodic) {
      if (dx > 0.5 * W) {
        dx -= W;
      } else if (dx < -0.5 * W) {
        dx += W;
      }
      if (dy > 0.5 * H) {
        dy -= H;
      } else if (dy < -0.5 * H) {
        dy += H;
      }
    } else {
      (void)dx;
      (void)dy;
    }
  }

  // Relative position and velocity of b at a's time T.
  void relative(const Grain& a, const Grain& b, std::uint32_t j, double T, double& dx, double& dy, double& ux,
                double& uy) const {
    const double dt = T - b.t;
    if constexpr (kGravity) {
      if (gm == nullptr) {  // every grain in flight: no factor (the same rounding as a factor of 1)
        dx = b.x + (b.vx + 0.5 * gx * dt) * dt - a.x;
        dy = b.y + (b.vy + 0.5 * gy * dt) * dt - a.y;
        ux = b.vx + gx * dt - a.vx;
        uy = b.vy + gy * dt - a.vy;
      } else {
        const double f = gm[j];
        dx = b.x + (b.vx + 0.5 * f * gx * dt) * dt - a.x;
        dy = b.y + (b.vy + 0.5 * f * gy * dt) * dt - a.y;
        ux = b.vx + f * gx * dt - a.vx;
        uy = b.vy + f * gy * dt - a.vy;
      }
    } else {
      (void)j;
      dx = b.x + b.vx * dt - a.x;
      dy = b.y + b.vy * dt - a.y;
      ux = b.vx - a.vx;
      uy = b.vy - a.vy;
    }
    wrap(dx, dy);
  }

  // Branch-free: every candidate is computed in full (square root included)
  // and the tests are folded into one mask, so the loop has no data-dependent
  // branch to mispredict; best and partner are updated by selects. Measured
  // slower than scan() (docs/performance.md: the square root and division of
  // every candidate cost more than the mispredictions they avoid), so the
  // engine does not use it; kept for the micro-benchmark.
  void scan_branchfree(const Grain& a, std::uint32_t i, const Grain* g, const std::uint32_t* m, std::uint32_t n, double& best,
            std::uint32_t& partner) const {
    const double T = a.t;
    double bst = best;
    std::uint32_t who = partner;
    for (std::uint32_t k = 0; k < n; ++k) {
      const std::uint32_t j = m[k];
      const Grain& b = g[j];
      double dx, dy, ux, uy;
      relative(a, b, j, T, dx, dy, ux, uy);
      const double bb = dx * ux + dy * uy;
      const double sig = a.r + b.r;
      const double c2 = dx * dx + dy * dy - sig * sig;
      const double aa = ux * ux + uy * uy;
      const double disc = bb * bb - aa * c2;
      const double root = std::sqrt(std::max(disc, 0.0));
      const bool overlap = c2 <= 0.0;
      const double tau = overlap ? 0.0 : c2 / (-bb + root);
      const double t = T + tau;
      const bool counts = (j != i) & (bb < 0.0) & (overlap | ((c2 < (bst - T) * (-2.0 * bb)) & (disc >= 0.0)));
      const bool wins = counts & ((t < bst) | ((t == bst) & (j < who) & (t < kInf)));
      bst = wins ? t : bst;
      who = wins ? j : who;
    }
    best = bst;
    partner = who;
  }

  // The engine's kernel: early exits for other-than-approaching pairs and for
  // candidates whose lower bound cannot beat the best so far.
  void scan(const Grain& a, std::uint32_t i, const Grain* g, const std::uint32_t* m, std::uint32_t n,
                    double& best, std::uint32_t& partner) const {
    const double T = a.t;
    for (std::uint32_t k = 0; k < n; ++k) {
      const std::uint32_t j = m[k];
      if (j == i) continue;
      // A grain at rest (gm = 0) is a fixed obstacle: relative to it a falling
      // grain moves on a parabola, not a line, so the caller predicts it.
      if constexpr (kGravity) {
        if (gm != nullptr && gm[j] == 0.0) continue;
      }
      const Grain& b = g[j];
      double dx, dy, ux, uy;
      relative(a, b, j, T, dx, dy, ux, uy);
      const double bb = dx * ux + dy * uy;
      if (bb >= 0.0) continue;  // receding (or tangent): never
      const double sig = a.r + b.r;
      const double c2 = dx * dx + dy * dy - sig * sig;
      double tau;
      if (c2 <= 0.0) {
        tau = 0.0;  // rounding overlap, approaching: collide now
      } else {
        // tau >= c2 / (-2 bb): skip the square root when even that bound is
        // no earlier than the best so far (best - T = inf never prunes).
        if (c2 >= (best - T) * (-2.0 * bb)) continue;
        const double aa = ux * ux + uy * uy;
        const double disc = bb * bb - aa * c2;
        if (disc < 0.0) continue;
        tau = c2 / (-bb + std::sqrt(disc));
      }
      const double t = T + tau;
      if (t < best || (t == best && j < partner && t < kInf)) {
        best = t;
        partner = j;
      }
    }
  }
};

}  // namespace granular::detail
