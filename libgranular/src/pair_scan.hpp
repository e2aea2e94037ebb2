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
// cannot win). The minimum is taken with exact ties broken by the smaller tie
// rank (rank[j], the engine's per-grain rank, engine_core.hpp; the index j
// itself when rank is null), so the result depends neither on the members'
// order (except through that bound) nor on the order grains are stored in.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#if defined(__x86_64__) && defined(__GNUC__)
// AVX2 kernels compiled for that target only (target attribute) and chosen at
// run time: the Release build has no -march.
#define GRANULAR_PAIR_SCAN_AVX2 1
#include <immintrin.h>
#endif

#include "engine_core.hpp"

namespace granular::detail {

// Whether the pair scan's pass 1 runs in AVX2 lanes: the processor has AVX2,
// unless GRANULAR_SIMD=sse2 in the environment (a measurement switch: both
// give the same bits).
#if defined(GRANULAR_PAIR_SCAN_AVX2)
inline const bool kPairScanAvx2 = [] {
  __builtin_cpu_init();
  const char* e = std::getenv("GRANULAR_SIMD");
  if (e != nullptr && std::strcmp(e, "sse2") == 0) return false;
  return __builtin_cpu_supports("avx2") != 0;
}();
#else
inline const bool kPairScanAvx2 = false;
#endif

template <bool kGravity, bool kPeriodic>
struct PairScan {
  double gx = 0, gy = 0;  // gravity (used when kGravity)
  double W = 0, H = 0;    // periodic box (used when kPeriodic)
  // Per-grain gravity factors gm[j] (used when kGravity): 1 for a grain in
  // flight, 0 for one held at rest, which does not follow gravity; nullptr:
  // every grain is in flight. Kept beside the grains rather than in Grain, so
  // that scenes without resting grains do not pay for it in memory.
  const double* gm = nullptr;
  // Tie ranks rank[j] (nullptr: the index j is the rank). Read only at an
  // exact tie of two finite times.
  const std::uint32_t* rank = nullptr;
  // Pass 1 of scan_gathered in AVX2 lanes (pass1_avx2; only where the
  // processor has them).
  bool avx2 = kPairScanAvx2;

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

  // The terms every kernel computes for a candidate b, written once so that
  // they round alike everywhere: u (relative()), bb = d.u and
  // c2 = |d|^2 - (a.r + b.r)^2, in this order of operations. |u|^2 is
  // speed2(), computed only by the kernels that need it.
  struct Terms {
    double bb, c2, ux, uy;
    double speed2() const { return ux * ux + uy * uy; }
  };
  [[gnu::always_inline]] Terms terms(const Grain& a, const Grain& b, std::uint32_t j, double T) const {
    double dx, dy, ux, uy;
    relative(a, b, j, T, dx, dy, ux, uy);
    const double bb = dx * ux + dy * uy;
    const double sig = a.r + b.r;
    return {bb, dx * dx + dy * dy - sig * sig, ux, uy};
  }

  // The contact time tau of an approaching candidate (bb < 0) with terms bb
  // and c2, when it may beat best: tau = 0 for c2 <= 0 (a rounding overlap:
  // collide now), else c2 / (-bb + sqrt(bb^2 - |u|^2 c2)). False when the
  // pruning bound tau >= c2 / (-2 bb) is no earlier than best - T (best - T =
  // inf never prunes) or the discriminant is negative (a miss). aa() gives
  // |u|^2, asked for only past the bound.
  template <typename Speed2>
  [[gnu::always_inline]] static bool contact(double T, double best, double bb, double c2, Speed2 aa, double& tau) {
    if (c2 <= 0.0) {
      tau = 0.0;
      return true;
    }
    if (c2 >= (best - T) * (-2.0 * bb)) return false;
    const double disc = bb * bb - aa() * c2;
    if (disc < 0.0) return false;
    tau = c2 / (-bb + std::sqrt(disc));
    return true;
  }
  // Whether candidate j goes before the best's partner at an exact tie.
  bool ranks_before(std::uint32_t j, std::uint32_t partner) const {
    return rank == nullptr ? j < partner : rank[j] < rank[partner];
  }
  // The minimum with exact ties broken by the smaller rank.
  [[gnu::always_inline]] void keep_earliest(double t, std::uint32_t j, double& best, std::uint32_t& partner) const {
    if (t < best || (t == best && t < kInf && ranks_before(j, partner))) {
      best = t;
      partner = j;
    }
  }

  // Branch-free: every candidate is computed in full (square root included)
  // and the tests are folded into one mask, so the loop has no data-dependent
  // branch to mispredict; best and partner are updated by selects. Measured
  // slower than scan() (docs/performance.md: the square root and division of
  // every candidate cost more than the mispredictions they avoid), so the
  // engine does not use it; kept for the micro-benchmark.
  void scan_branchfree(const Grain& a, std::uint32_t i, const Grain* g, const std::uint32_t* m, std::uint32_t n,
                       double& best, std::uint32_t& partner) const {
    const double T = a.t;
    double bst = best;
    std::uint32_t who = partner;
    for (std::uint32_t k = 0; k < n; ++k) {
      const std::uint32_t j = m[k];
      const Terms c = terms(a, g[j], j, T);
      const double bb = c.bb, c2 = c.c2;
      const double aa = c.speed2();
      const double disc = bb * bb - aa * c2;
      const double root = std::sqrt(std::max(disc, 0.0));
      const bool overlap = c2 <= 0.0;
      const double tau = overlap ? 0.0 : c2 / (-bb + root);
      const double t = T + tau;
      const bool counts = (j != i) & (bb < 0.0) & (overlap | ((c2 < (bst - T) * (-2.0 * bb)) & (disc >= 0.0)));
      const bool wins = counts & ((t < bst) | ((t == bst) & (t < kInf) && ranks_before(j, who)));
      bst = wins ? t : bst;
      who = wins ? j : who;
    }
    best = bst;
    partner = who;
  }

  // The engine's kernel, in two passes over candidates gathered from several
  // cells (m: their indices, n of them, cell after cell in scan order):
  // 1. branch-free: every candidate's bb, c2 and |u|^2, kept (compacted into
  //    the scratch arrays) when it is another grain and approaching (bb < 0);
  //    nothing in this pass depends on the best so far, so no branch depends
  //    on the data;
  // 2. the survivors in the same order with scan()'s pruning bound, square
  //    root and minimum.
  // scan() skips exactly the candidates pass 1 drops (j == i, bb >= 0)
  // without touching the best, so both see the same best at every survivor
  // and give the same result to the bit. m and the scratch arrays have room for
  // n + 3 entries.
  struct Scratch {
    std::uint32_t* j;
    double* bb;
    double* c2;
    double* aa;
  };
  [[gnu::always_inline]] void scan_gathered(const Grain& a, std::uint32_t i, const Grain* g, std::uint32_t* m,
                                            std::uint32_t n, const Scratch& s, double& best,
                                            std::uint32_t& partner) const {
    const double T = a.t;
    std::uint32_t kept = 0;
    std::uint32_t k = 0;
#if defined(GRANULAR_PAIR_SCAN_AVX2)
    // Pass 1 in AVX2 lanes (out of line: the compiler cannot inline code for
    // that target into code for the baseline).
    if (avx2) {
      scan_gathered_avx2(a, i, g, m, n, s, best, partner);
      return;
    }
#endif
#if defined(__SSE2__)
    // Not for periodic boxes: there the two-lane pass measured slower than
    // the scalar pass (docs/performance.md).
    if constexpr (!kPeriodic) {
      kept = pass1_sse2(a, i, g, m, n, s);
      k = n;
    }
#endif
    for (; k < n; ++k) {
      const std::uint32_t j = m[k];
      const Terms c = terms(a, g[j], j, T);
      s.j[kept] = j;
      s.bb[kept] = c.bb;
      s.c2[kept] = c.c2;
      s.aa[kept] = c.speed2();
      kept += static_cast<std::uint32_t>((c.bb < 0.0) & (j != i));
    }
    survivors(T, s, kept, best, partner);
  }

#if defined(__SSE2__)
  // Pass 1 two candidates at a time in SSE2 lanes (part of every x86-64, so
  // no dispatch): the scalar pass's operations in the same order on each lane
  // (no FMA: the Release build has no -march), so the same bits. m must have
  // room for one more entry: an odd count is padded with i itself, which the
  // mask drops.
  [[gnu::always_inline]] std::uint32_t pass1_sse2(const Grain& a, std::uint32_t i, const Grain* g, std::uint32_t* m,
                                                  std::uint32_t n, const Scratch& s) const {
    m[n] = i;
    const __m128d T = _mm_set1_pd(a.t);
    const __m128d ax = _mm_set1_pd(a.x), ay = _mm_set1_pd(a.y);
    const __m128d avx = _mm_set1_pd(a.vx), avy = _mm_set1_pd(a.vy);
    const __m128d ar = _mm_set1_pd(a.r);
    const __m128d zero = _mm_setzero_pd();
    std::uint32_t kept = 0;
    for (std::uint32_t k = 0; k < n; k += 2) {
      const std::uint32_t j0 = m[k], j1 = m[k + 1];
      const Grain& b0 = g[j0];
      const Grain& b1 = g[j1];
      const __m128d p0 = _mm_loadu_pd(&b0.x), p1 = _mm_loadu_pd(&b1.x);
      const __m128d v0 = _mm_loadu_pd(&b0.vx), v1 = _mm_loadu_pd(&b1.vx);
      const __m128d q0 = _mm_loadu_pd(&b0.t), q1 = _mm_loadu_pd(&b1.t);
      const __m128d X = _mm_unpacklo_pd(p0, p1), Y = _mm_unpackhi_pd(p0, p1);
      const __m128d VX = _mm_unpacklo_pd(v0, v1), VY = _mm_unpackhi_pd(v0, v1);
      const __m128d Tb = _mm_unpacklo_pd(q0, q1), R = _mm_unpackhi_pd(q0, q1);
      const __m128d dt = _mm_sub_pd(T, Tb);
      __m128d dx, dy, ux, uy;
      if constexpr (kGravity) {
        __m128d hgx, hgy, fgx, fgy;  // 0.5 gm g and gm g, as relative() rounds them
        if (gm == nullptr) {
          hgx = _mm_set1_pd(0.5 * gx);
          hgy = _mm_set1_pd(0.5 * gy);
          fgx = _mm_set1_pd(gx);
          fgy = _mm_set1_pd(gy);
        } else {
          const __m128d f = _mm_set_pd(gm[j1], gm[j0]);
          const __m128d hf = _mm_mul_pd(_mm_set1_pd(0.5), f);
          hgx = _mm_mul_pd(hf, _mm_set1_pd(gx));
          hgy = _mm_mul_pd(hf, _mm_set1_pd(gy));
          fgx = _mm_mul_pd(f, _mm_set1_pd(gx));
          fgy = _mm_mul_pd(f, _mm_set1_pd(gy));
        }
        dx = _mm_sub_pd(_mm_add_pd(X, _mm_mul_pd(_mm_add_pd(VX, _mm_mul_pd(hgx, dt)), dt)), ax);
        dy = _mm_sub_pd(_mm_add_pd(Y, _mm_mul_pd(_mm_add_pd(VY, _mm_mul_pd(hgy, dt)), dt)), ay);
        ux = _mm_sub_pd(_mm_add_pd(VX, _mm_mul_pd(fgx, dt)), avx);
        uy = _mm_sub_pd(_mm_add_pd(VY, _mm_mul_pd(fgy, dt)), avy);
      } else {
        dx = _mm_sub_pd(_mm_add_pd(X, _mm_mul_pd(VX, dt)), ax);
        dy = _mm_sub_pd(_mm_add_pd(Y, _mm_mul_pd(VY, dt)), ay);
        ux = _mm_sub_pd(VX, avx);
        uy = _mm_sub_pd(VY, avy);
      }
      if constexpr (kPeriodic) {
        dx = wrap_lanes(dx, W);
        dy = wrap_lanes(dy, H);
      }
      const __m128d bb = _mm_add_pd(_mm_mul_pd(dx, ux), _mm_mul_pd(dy, uy));
      const __m128d sig = _mm_add_pd(ar, R);
      const __m128d c2 = _mm_sub_pd(_mm_add_pd(_mm_mul_pd(dx, dx), _mm_mul_pd(dy, dy)), _mm_mul_pd(sig, sig));
      const __m128d aa = _mm_add_pd(_mm_mul_pd(ux, ux), _mm_mul_pd(uy, uy));
      const int approach = _mm_movemask_pd(_mm_cmplt_pd(bb, zero));
      s.j[kept] = j0;
      _mm_store_sd(s.bb + kept, bb);
      _mm_store_sd(s.c2 + kept, c2);
      _mm_store_sd(s.aa + kept, aa);
      kept += static_cast<std::uint32_t>((approach & 1) & (j0 != i));
      s.j[kept] = j1;
      _mm_storeh_pd(s.bb + kept, bb);
      _mm_storeh_pd(s.c2 + kept, c2);
      _mm_storeh_pd(s.aa + kept, aa);
      kept += static_cast<std::uint32_t>((approach >> 1) & (j1 != i));
    }
    return kept;
  }
  // wrap() on both lanes by selects: d - L where d > L/2, d + L where d < -L/2.
  static __m128d wrap_lanes(__m128d d, double L) {
    const __m128d hi = _mm_cmpgt_pd(d, _mm_set1_pd(0.5 * L));
    const __m128d lo = _mm_cmplt_pd(d, _mm_set1_pd(-0.5 * L));
    const __m128d Lv = _mm_set1_pd(L);
    const __m128d keep = _mm_andnot_pd(_mm_or_pd(hi, lo), d);
    return _mm_or_pd(keep, _mm_or_pd(_mm_and_pd(hi, _mm_sub_pd(d, Lv)), _mm_and_pd(lo, _mm_add_pd(d, Lv))));
  }
#endif

#if defined(GRANULAR_PAIR_SCAN_AVX2)
  // scan_gathered with pass 1 in AVX2 lanes (pass1_avx2), for walled and
  // periodic scenes alike; pass 2 is compiled for the baseline target, as
  // everywhere (valgrind, the project's instruction counter, decodes the
  // AVX2 pass but not every VEX form the compiler emits for pass 2). Out of
  // line, called first in scan_gathered: the inlined baseline kernel then
  // contains no call, across which its constants would have to be spilled.
  [[gnu::noinline]] void scan_gathered_avx2(const Grain& a, std::uint32_t i, const Grain* g, std::uint32_t* m,
                                            std::uint32_t n, const Scratch& s, double& best,
                                            std::uint32_t& partner) const {
    survivors(a.t, s, pass1_avx2(a, i, g, m, n, s), best, partner);
  }
  // Pass 1 four candidates at a time in AVX2 lanes: pass1_sse2's operations
  // per lane (no FMA: the target is avx2 alone), so the same bits. The
  // survivors of each group of four are packed in lane order by one
  // permutation per array (kPack) and stored whole, so the scratch arrays and
  // m must have room for n + 3 entries: the count is padded with i itself,
  // which the mask drops.
  __attribute__((target("avx2"))) std::uint32_t pass1_avx2(const Grain& a, std::uint32_t i, const Grain* g,
                                                           std::uint32_t* m, std::uint32_t n, const Scratch& s) const {
    m[n] = i;
    m[n + 1] = i;
    m[n + 2] = i;
    const __m256d T = _mm256_set1_pd(a.t);
    const __m256d ax = _mm256_set1_pd(a.x), ay = _mm256_set1_pd(a.y);
    const __m256d avx = _mm256_set1_pd(a.vx), avy = _mm256_set1_pd(a.vy);
    const __m256d ar = _mm256_set1_pd(a.r);
    const __m256d zero = _mm256_setzero_pd();
    const __m128i self = _mm_set1_epi32(static_cast<int>(i));
    std::uint32_t kept = 0;
    for (std::uint32_t k = 0; k < n; k += 4) {
      const __m128i jv = _mm_loadu_si128(reinterpret_cast<const __m128i*>(m + k));
      const std::uint32_t j0 = m[k], j1 = m[k + 1], j2 = m[k + 2], j3 = m[k + 3];
      const Grain& b0 = g[j0];
      const Grain& b1 = g[j1];
      const Grain& b2 = g[j2];
      const Grain& b3 = g[j3];
      // (x, y) of b0 and b2 in one register, of b1 and b3 in another: the
      // unpacks give x and y of all four in lane order; the same for the
      // velocities and for (t, r).
      const __m256d p02 = _mm256_loadu2_m128d(&b2.x, &b0.x), p13 = _mm256_loadu2_m128d(&b3.x, &b1.x);
      const __m256d v02 = _mm256_loadu2_m128d(&b2.vx, &b0.vx), v13 = _mm256_loadu2_m128d(&b3.vx, &b1.vx);
      const __m256d q02 = _mm256_loadu2_m128d(&b2.t, &b0.t), q13 = _mm256_loadu2_m128d(&b3.t, &b1.t);
      const __m256d X = _mm256_unpacklo_pd(p02, p13), Y = _mm256_unpackhi_pd(p02, p13);
      const __m256d VX = _mm256_unpacklo_pd(v02, v13), VY = _mm256_unpackhi_pd(v02, v13);
      const __m256d Tb = _mm256_unpacklo_pd(q02, q13), R = _mm256_unpackhi_pd(q02, q13);
      const __m256d dt = _mm256_sub_pd(T, Tb);
      __m256d dx, dy, ux, uy;
      if constexpr (kGravity) {
        __m256d hgx, hgy, fgx, fgy;  // 0.5 gm g and gm g, as relative() rounds them
        if (gm == nullptr) {
          hgx = _mm256_set1_pd(0.5 * gx);
          hgy = _mm256_set1_pd(0.5 * gy);
          fgx = _mm256_set1_pd(gx);
          fgy = _mm256_set1_pd(gy);
        } else {
          const __m256d f = _mm256_set_pd(gm[j3], gm[j2], gm[j1], gm[j0]);
          const __m256d hf = _mm256_mul_pd(_mm256_set1_pd(0.5), f);
          hgx = _mm256_mul_pd(hf, _mm256_set1_pd(gx));
          hgy = _mm256_mul_pd(hf, _mm256_set1_pd(gy));
          fgx = _mm256_mul_pd(f, _mm256_set1_pd(gx));
          fgy = _mm256_mul_pd(f, _mm256_set1_pd(gy));
        }
        dx = _mm256_sub_pd(_mm256_add_pd(X, _mm256_mul_pd(_mm256_add_pd(VX, _mm256_mul_pd(hgx, dt)), dt)), ax);
        dy = _mm256_sub_pd(_mm256_add_pd(Y, _mm256_mul_pd(_mm256_add_pd(VY, _mm256_mul_pd(hgy, dt)), dt)), ay);
        ux = _mm256_sub_pd(_mm256_add_pd(VX, _mm256_mul_pd(fgx, dt)), avx);
        uy = _mm256_sub_pd(_mm256_add_pd(VY, _mm256_mul_pd(fgy, dt)), avy);
      } else {
        dx = _mm256_sub_pd(_mm256_add_pd(X, _mm256_mul_pd(VX, dt)), ax);
        dy = _mm256_sub_pd(_mm256_add_pd(Y, _mm256_mul_pd(VY, dt)), ay);
        ux = _mm256_sub_pd(VX, avx);
        uy = _mm256_sub_pd(VY, avy);
      }
      if constexpr (kPeriodic) {
        dx = wrap_lanes4(dx, W);
        dy = wrap_lanes4(dy, H);
      }
      const __m256d bb = _mm256_add_pd(_mm256_mul_pd(dx, ux), _mm256_mul_pd(dy, uy));
      const __m256d sig = _mm256_add_pd(ar, R);
      const __m256d c2 =
          _mm256_sub_pd(_mm256_add_pd(_mm256_mul_pd(dx, dx), _mm256_mul_pd(dy, dy)), _mm256_mul_pd(sig, sig));
      const __m256d aa = _mm256_add_pd(_mm256_mul_pd(ux, ux), _mm256_mul_pd(uy, uy));
      const int approach = _mm256_movemask_pd(_mm256_cmp_pd(bb, zero, _CMP_LT_OQ));
      const int other = ~_mm_movemask_ps(_mm_castsi128_ps(_mm_cmpeq_epi32(jv, self)));
      const unsigned mask = static_cast<unsigned>(approach & other & 0xf);
      const __m256i perm = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(kPack[mask]));
      // (No lambda here: it would not inherit the function's target.)
      _mm256_storeu_pd(s.bb + kept, _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(bb), perm)));
      _mm256_storeu_pd(s.c2 + kept, _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(c2), perm)));
      _mm256_storeu_pd(s.aa + kept, _mm256_castps_pd(_mm256_permutevar8x32_ps(_mm256_castpd_ps(aa), perm)));
      const __m128i pj = _mm_loadu_si128(reinterpret_cast<const __m128i*>(kPackJ[mask]));
      _mm_storeu_si128(reinterpret_cast<__m128i*>(s.j + kept),
                       _mm_castps_si128(_mm_permutevar_ps(_mm_castsi128_ps(jv), pj)));
      kept += static_cast<std::uint32_t>(kPackJ[mask][4]);
    }
    return kept;
  }
  // wrap() on four lanes by blends: d - L where d > L/2, d + L where d < -L/2.
  __attribute__((target("avx2"))) static __m256d wrap_lanes4(__m256d d, double L) {
    const __m256d hi = _mm256_cmp_pd(d, _mm256_set1_pd(0.5 * L), _CMP_GT_OQ);
    const __m256d lo = _mm256_cmp_pd(d, _mm256_set1_pd(-0.5 * L), _CMP_LT_OQ);
    const __m256d Lv = _mm256_set1_pd(L);
    return _mm256_blendv_pd(_mm256_blendv_pd(d, _mm256_add_pd(d, Lv), lo), _mm256_sub_pd(d, Lv), hi);
  }
  // For each 4-bit mask of lanes kept: the 32-bit source indices that move
  // the kept doubles to the front in lane order (kPack), the same for 32-bit
  // values, followed by the number kept (kPackJ[mask][4]).
  static constexpr std::int32_t kPack[16][8] = {
      {0, 1, 0, 1, 0, 1, 0, 1}, {0, 1, 0, 1, 0, 1, 0, 1}, {2, 3, 0, 1, 0, 1, 0, 1}, {0, 1, 2, 3, 0, 1, 0, 1},
      {4, 5, 0, 1, 0, 1, 0, 1}, {0, 1, 4, 5, 0, 1, 0, 1}, {2, 3, 4, 5, 0, 1, 0, 1}, {0, 1, 2, 3, 4, 5, 0, 1},
      {6, 7, 0, 1, 0, 1, 0, 1}, {0, 1, 6, 7, 0, 1, 0, 1}, {2, 3, 6, 7, 0, 1, 0, 1}, {0, 1, 2, 3, 6, 7, 0, 1},
      {4, 5, 6, 7, 0, 1, 0, 1}, {0, 1, 4, 5, 6, 7, 0, 1}, {2, 3, 4, 5, 6, 7, 0, 1}, {0, 1, 2, 3, 4, 5, 6, 7}};
  static constexpr std::int32_t kPackJ[16][5] = {{0, 0, 0, 0, 0}, {0, 0, 0, 0, 1}, {1, 0, 0, 0, 1}, {0, 1, 0, 0, 2},
                                                 {2, 0, 0, 0, 1}, {0, 2, 0, 0, 2}, {1, 2, 0, 0, 2}, {0, 1, 2, 0, 3},
                                                 {3, 0, 0, 0, 1}, {0, 3, 0, 0, 2}, {1, 3, 0, 0, 2}, {0, 1, 3, 0, 3},
                                                 {2, 3, 0, 0, 2}, {0, 2, 3, 0, 3}, {1, 2, 3, 0, 3}, {0, 1, 2, 3, 4}};
#endif

  // Pass 2 of scan_gathered: the candidates kept by pass 1, in order, in two
  // steps.
  // a. Every survivor's contact time t = T + tau, tau = 0 for c2 <= 0, else
  //    c2 / (-bb + sqrt(bb^2 - |u|^2 c2)): contact()'s operations in the
  //    same order (two survivors per iteration in SSE2 lanes, no FMA), so the
  //    same bits; written over s.aa. A miss (negative discriminant) gives
  //    t = NaN, which keep_earliest never takes (NaN < best and NaN == best
  //    are false), just as contact() drops it.
  // b. contact()'s sequential decision on the precomputed t: a survivor
  //    counts when c2 <= 0 or c2 < (best - T) (-2 bb) (written !(c2 >= ...),
  //    contact()'s test, so that a NaN decides alike), then keep_earliest.
  //    The square root and the division are off the chain that carries the
  //    best from one survivor to the next, and the decision and the minimum
  //    are selects, so the step has no data-dependent branch except at an
  //    exact tie of finite times (the rank lookup).
  // The survivors see the same best as in contact()'s loop, take the same
  // decisions and give the same result to the bit.
  [[gnu::always_inline]] void survivors(double T, const Scratch& s, std::uint32_t kept, double& best,
                                        std::uint32_t& partner) const {
    contact_times(T, s, kept);
#if defined(__SSE2__)
    // The selects in SSE2 registers (left to the compiler, they became
    // branches). D = best - T is carried beside the best: after a win it is
    // t - T, the same bits as best - T, one subtraction fewer on the chain.
    __m128d bst = _mm_set_sd(best);
    __m128d D = _mm_set_sd(best - T);
    const __m128d Tv = _mm_set_sd(T);
    const __m128d zero = _mm_setzero_pd(), m2 = _mm_set_sd(-2.0), inf = _mm_set_sd(kInf);
    std::uint32_t who = partner;
    for (std::uint32_t k = 0; k < kept; ++k) {
      const __m128d c2 = _mm_load_sd(s.c2 + k), t = _mm_load_sd(s.aa + k);
      const __m128d bound = _mm_mul_sd(D, _mm_mul_sd(m2, _mm_load_sd(s.bb + k)));
      const __m128d counts = _mm_or_pd(_mm_cmple_sd(c2, zero), _mm_cmpnge_sd(c2, bound));
      __m128d wins = _mm_and_pd(counts, _mm_cmplt_sd(t, bst));
      const std::uint32_t j = s.j[k];
      // An exact tie of finite times: the rank decides (rare).
      const __m128d tie = _mm_and_pd(_mm_and_pd(counts, _mm_cmpeq_sd(t, bst)), _mm_cmplt_sd(t, inf));
      if (__builtin_expect(_mm_movemask_pd(tie) & 1, 0) && ranks_before(j, who)) wins = tie;
      const int w = _mm_movemask_pd(wins) & 1;
      bst = _mm_or_pd(_mm_and_pd(wins, t), _mm_andnot_pd(wins, bst));
      D = _mm_or_pd(_mm_and_pd(wins, _mm_sub_sd(t, Tv)), _mm_andnot_pd(wins, D));
      who ^= (who ^ j) & (0u - static_cast<std::uint32_t>(w));
    }
    best = _mm_cvtsd_f64(bst);
    partner = who;
#else
    double bst = best;
    std::uint32_t who = partner;
    for (std::uint32_t k = 0; k < kept; ++k) {
      const double c2 = s.c2[k], t = s.aa[k];
      const std::uint32_t j = s.j[k];
      const bool counts = (c2 <= 0.0) | !(c2 >= (bst - T) * (-2.0 * s.bb[k]));
      const bool wins = counts & ((t < bst) | ((t == bst) & (t < kInf) && ranks_before(j, who)));
      bst = wins ? t : bst;
      who = wins ? j : who;
    }
    best = bst;
    partner = who;
#endif
  }
  // Step a of survivors(): s.aa[k] = t for k < kept (the scratch arrays have
  // room for one more entry: an odd count computes one entry past it, unused).
  [[gnu::always_inline]] static void contact_times(double T, const Scratch& s, std::uint32_t kept) {
#if defined(__SSE2__)
    const __m128d Tv = _mm_set1_pd(T);
    const __m128d T0 = _mm_set1_pd(T + 0.0);
    const __m128d zero = _mm_setzero_pd();
    const __m128d sign = _mm_set1_pd(-0.0);
    for (std::uint32_t k = 0; k < kept; k += 2) {
      const __m128d bb = _mm_loadu_pd(s.bb + k), c2 = _mm_loadu_pd(s.c2 + k), aa = _mm_loadu_pd(s.aa + k);
      const __m128d disc = _mm_sub_pd(_mm_mul_pd(bb, bb), _mm_mul_pd(aa, c2));
      const __m128d tau = _mm_div_pd(c2, _mm_add_pd(_mm_xor_pd(bb, sign), _mm_sqrt_pd(disc)));
      const __m128d t = _mm_add_pd(Tv, tau);
      const __m128d over = _mm_cmple_pd(c2, zero);
      _mm_storeu_pd(s.aa + k, _mm_or_pd(_mm_and_pd(over, T0), _mm_andnot_pd(over, t)));
    }
#else
    for (std::uint32_t k = 0; k < kept; ++k) {
      const double bb = s.bb[k], c2 = s.c2[k];
      s.aa[k] = c2 <= 0.0 ? T + 0.0 : T + c2 / (-bb + std::sqrt(bb * bb - s.aa[k] * c2));
    }
#endif
  }

  // The former engine kernel over one cell: early exits for other-than-approaching pairs and for
  // candidates whose lower bound cannot beat the best so far.
  void scan(const Grain& a, std::uint32_t i, const Grain* g, const std::uint32_t* m, std::uint32_t n, double& best,
            std::uint32_t& partner) const {
    const double T = a.t;
    for (std::uint32_t k = 0; k < n; ++k) {
      const std::uint32_t j = m[k];
      if (j == i) continue;
      // A grain at rest (gm = 0) is a fixed obstacle: relative to it a falling
      // grain moves on a parabola, not a line, so the caller predicts it.
      if constexpr (kGravity) {
        if (gm != nullptr && gm[j] == 0.0) continue;
      }
      const Terms c = terms(a, g[j], j, T);
      if (c.bb >= 0.0) continue;  // receding (or tangent): never
      double tau;
      if (!contact(
              T, best, c.bb, c.c2, [&] { return c.speed2(); }, tau))
        continue;
      keep_earliest(T + tau, j, best, partner);
    }
  }
};

}  // namespace granular::detail
