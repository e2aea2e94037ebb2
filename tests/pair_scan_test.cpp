// The engine's pair-scan kernel (PairScan::scan_gathered, pair_scan.hpp)
// against the per-cell kernel PairScan::scan, written independently (early
// exits, contact() and keep_earliest one candidate at a time): on random
// neighbourhoods with gravity or without, walled or periodic, and with the
// cases that decide at the edges of the arithmetic — exact ties of the contact
// time (identical copies of a grain, broken by rank), rounding overlaps
// (c2 <= 0, contact now), misses (negative discriminant), receding pairs and
// the scanning grain itself among the candidates — both give the same earliest
// time to the bit and the same partner, from an infinite best and from a
// finite one (the pruning bound active from the first candidate); pass 1 in
// each of its forms (scalar, SSE2, AVX2 where the processor has it).
#include <gtest/gtest.h>

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <numeric>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "engine_core.hpp"
#include "pair_scan.hpp"

namespace {

using granular::detail::Grain;
using granular::detail::kInf;

std::uint64_t bits(double x) {
  std::uint64_t b;
  std::memcpy(&b, &x, sizeof b);
  return b;
}

// A neighbourhood of grain 0: n grains within a few diameters of it, with
// copies of earlier grains (exact ties), a grain overlapping grain 0 by a
// rounding-sized amount and slow grains that pass by (misses).
std::vector<Grain> neighbourhood(std::mt19937_64& rng, int n, double box) {
  std::uniform_real_distribution<double> pos(-box, box), vel(-1.0, 1.0), dt(-0.01, 0.0), rad(0.45, 0.55);
  std::vector<Grain> g(static_cast<std::size_t>(n));
  g[0] = Grain{0.0, 0.0, vel(rng), vel(rng), 0.0, 0.5, 0, 0};
  for (int k = 1; k < n; ++k) {
    Grain& b = g[static_cast<std::size_t>(k)];
    b = Grain{pos(rng), pos(rng), vel(rng), vel(rng), dt(rng), rad(rng), 0, 0};
    if (k % 7 == 3) b = g[static_cast<std::size_t>(k - 2)];  // an exact copy: the same contact time
    if (k % 11 == 5) {                                       // touching grain 0 (c2 within rounding of 0)
      b.t = 0.0;
      b.x = g[0].r + b.r;
      b.y = 0.0;
      b.vx = g[0].vx - 0.5;
    }
  }
  return g;
}

// Both kernels on the candidates `order` (indices into g, the scanning grain
// 0 among them) from the best `start`: the same earliest time to the bit and
// the same partner. Returns the per-cell kernel's result.
template <typename Kernel>
std::pair<double, std::uint32_t> expect_same(const Kernel& k, const std::vector<Grain>& g,
                                             const std::vector<std::uint32_t>& order, double start,
                                             const std::string& what) {
  std::vector<std::uint32_t> m(order.size() + 3);  // the kernels' padding
  std::copy(order.begin(), order.end(), m.begin());
  std::vector<std::uint32_t> sj(m.size());
  std::vector<double> sbb(m.size()), sc2(m.size()), saa(m.size());
  const typename Kernel::Scratch s{sj.data(), sbb.data(), sc2.data(), saa.data()};
  const auto n = static_cast<std::uint32_t>(order.size());
  double best_ref = start, best = start;
  std::uint32_t who_ref = 0, who = 0;
  k.scan(g[0], 0, g.data(), m.data(), n, best_ref, who_ref);
  k.scan_gathered(g[0], 0, g.data(), m.data(), n, s, best, who);
  EXPECT_EQ(bits(best), bits(best_ref)) << what;
  EXPECT_EQ(who, who_ref) << what;
  return {best_ref, who_ref};
}

// Ranks in reverse slot order (so that the rank, not the slot, decides ties).
std::vector<std::uint32_t> reverse_ranks(std::size_t n) {
  std::vector<std::uint32_t> rank(n);
  for (std::uint32_t j = 0; j < n; ++j) rank[j] = static_cast<std::uint32_t>(n) - 1 - j;
  return rank;
}

template <bool kGravity, bool kPeriodic>
void expect_kernels_agree(std::uint64_t seed, bool avx2) {
  std::mt19937_64 rng(seed);
  granular::detail::PairScan<kGravity, kPeriodic> k{0.0, kGravity ? -0.7 : 0.0, 9.0, 9.0};
  k.avx2 = avx2;
  int scans = 0, finite = 0, ties = 0;
  for (int rep = 0; rep < 400; ++rep) {
    const std::string at = "seed " + std::to_string(seed) + " rep " + std::to_string(rep);
    const int n = 2 + rep % 40;
    const std::vector<Grain> g = neighbourhood(rng, n, rep % 2 ? 2.0 : 4.0);
    const std::vector<std::uint32_t> rank = reverse_ranks(g.size());
    k.rank = rep % 3 ? rank.data() : nullptr;
    // The candidates in shuffled order, the scanning grain (0) among them.
    std::vector<std::uint32_t> order(g.size());
    std::iota(order.begin(), order.end(), 0u);
    std::shuffle(order.begin(), order.end(), rng);
    for (const double start : {kInf, 0.3}) {
      ++scans;
      finite += expect_same(k, g, order, start, at).first < kInf;
      if (::testing::Test::HasFailure()) return;
    }
    // A tie on purpose: the same grain twice under two slots, the earlier
    // slot with the larger rank; the rank decides, in both kernels.
    std::vector<Grain> h = g;
    h.push_back(h[1]);
    h[1].x = h[0].x + 0.5 * (h[0].r + h[1].r);  // overlapping grain 0 ...
    h[1].y = h[0].y + 0.5 * (h[0].r + h[1].r);
    h[1].vx = h[0].vx;
    h[1].vy = h[0].vy - 1.0;  // ... and approaching it: contact now (c2 <= 0)
    h[1].t = 0.0;
    h.back() = h[1];
    const std::vector<std::uint32_t> hr = reverse_ranks(h.size());
    k.rank = hr.data();
    std::vector<std::uint32_t> in_slot_order(h.size());
    std::iota(in_slot_order.begin(), in_slot_order.end(), 0u);
    ties +=
        expect_same(k, h, in_slot_order, kInf, "tie, " + at).second == h.size() - 1;  // smallest rank: the last slot
    if (::testing::Test::HasFailure()) return;
  }
  // The cases the test is for did occur: finite results and rank-decided ties.
  EXPECT_GT(finite, scans / 4);
  EXPECT_GT(ties, 100);
}

// Pass 1 in SSE2 lanes (walled) or scalar (periodic), and in AVX2 lanes where
// the processor has them.
template <bool kGravity, bool kPeriodic>
void expect_kernels_agree_all(std::uint64_t seed) {
  expect_kernels_agree<kGravity, kPeriodic>(seed, false);
  if (granular::detail::kPairScanAvx2) expect_kernels_agree<kGravity, kPeriodic>(seed, true);
}

TEST(PairScan, GatheredKernelMatchesPerCellKernelWalled) { expect_kernels_agree_all<false, false>(11); }
TEST(PairScan, GatheredKernelMatchesPerCellKernelWalledGravity) { expect_kernels_agree_all<true, false>(12); }
TEST(PairScan, GatheredKernelMatchesPerCellKernelPeriodic) { expect_kernels_agree_all<false, true>(13); }
TEST(PairScan, GatheredKernelMatchesPerCellKernelPeriodicGravity) { expect_kernels_agree_all<true, true>(14); }

}  // namespace
