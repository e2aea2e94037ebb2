// granular — micro-benchmarks of the engine's inner pieces, each in isolation
// (Google Benchmark): the pair scan of one grain against its 3x3 cell
// neighbourhood, the event heap's update, and the cell lists (dense and
// sparse storage). They use the engine's private headers, so a change to one
// piece is measured without the rest of the event loop.
//
//   build/bench/granular_engine_micro_bench [--benchmark_filter=REGEX]
//
// The configurations are fixed (seeded) so that numbers from two builds are
// comparable; docs/performance.md lists what each one stands for.
#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <cstdint>
#include <random>
#include <vector>

#include "engine_core.hpp"
#include "pair_scan.hpp"

namespace {

using granular::detail::CalendarQueue;
using granular::detail::CellLists;
using granular::detail::EventHeap;
using granular::detail::Grain;

// A periodic elastic gas snapshot at packing fraction eta: N disks of radius 1
// on a jittered square lattice in cells of side >= 2, with unit-variance
// velocities and local times spread over [0, 0.01) (grains are advanced lazily
// in the engine, so partners' times differ).
struct Gas {
  std::vector<Grain> grains;
  CellLists cells;
  int nx = 0, ny = 0;
  double W = 0, H = 0;

  Gas(int n, double eta, std::uint64_t seed = 1) {
    const double area = n * std::numbers::pi / eta;
    const int side = static_cast<int>(std::ceil(std::sqrt(static_cast<double>(n))));
    W = H = std::sqrt(area);
    const double a = W / side;
    nx = ny = std::max(3, static_cast<int>(std::floor(W / 2.0)));
    const double cell_w = W / nx;
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> normal;
    std::uniform_real_distribution<double> uni(0.0, 1.0);
    const double jitter = std::max(0.0, a - 2.0) * 0.45;
    cells.init(static_cast<std::size_t>(nx) * ny, static_cast<std::size_t>(n), 8);
    for (int k = 0; k < n; ++k) {
      Grain b;
      b.x = (k % side + 0.5) * a + jitter * (2 * uni(rng) - 1) - 0.5 * W;
      b.y = (k / side + 0.5) * a + jitter * (2 * uni(rng) - 1);
      b.vx = normal(rng);
      b.vy = normal(rng);
      b.t = 0.01 * uni(rng);
      b.r = 1.0;
      const int cx = std::clamp(static_cast<int>(std::floor((b.x + 0.5 * W) / cell_w)), 0, nx - 1);
      const int cy = std::clamp(static_cast<int>(std::floor(b.y / cell_w)), 0, ny - 1);
      b.cell = static_cast<std::uint32_t>(cy * nx + cx);
      grains.push_back(b);
      cells.insert(b.cell, static_cast<std::uint32_t>(k));
    }
  }
};

// One 9-cell pair scan per iteration, over every grain in turn, with one of
// the kernels (which all give the same result):
// - kPerCell: PairScan::scan over each cell in turn (the former engine kernel);
// - kBranchFree: PairScan::scan_branchfree over each cell;
// - kGathered: the engine's: the 9 cells' members gathered
//   (CellLists::gather), then PairScan::scan_gathered (a branch-free pass 1,
//   in AVX2 lanes where the processor has them, else in SSE2 lanes for walled
//   scenes, then the survivors);
// - kGatheredBaseline: kGathered with the baseline pass 1 (PairScan::avx2
//   false: SSE2 lanes walled, scalar periodic), what GRANULAR_SIMD=sse2 runs.
// kPeriodic false runs the walled scenes' kernel on the same (periodic)
// configuration: the cost of the kernel without the image wrap.
enum Kernel { kPerCell, kBranchFree, kGathered, kGatheredBaseline };
template <bool kGravity, Kernel kKernel, bool kPeriodic = true>
void BM_PairScan9(benchmark::State& state) {
  Gas gas(static_cast<int>(state.range(0)), state.range(1) / 100.0);
  granular::detail::PairScan<kGravity, kPeriodic> scan{0.0, kGravity ? -1e-9 : 0.0, gas.W, gas.H};
  constexpr bool kGatherFirst = kKernel == kGathered || kKernel == kGatheredBaseline;
  if constexpr (kKernel == kGatheredBaseline) scan.avx2 = false;
  std::uint32_t i = 0;
  const auto n = static_cast<std::uint32_t>(gas.grains.size());
  std::uint64_t candidates = 0;
  const std::size_t room = 9 * std::size_t{8} + CellLists::kGatherCopy;
  std::vector<std::uint32_t> cand(room), sj(room);
  std::vector<double> sbb(room), sc2(room), saa(room);
  const typename granular::detail::PairScan<kGravity, kPeriodic>::Scratch scratch{sj.data(), sbb.data(), sc2.data(),
                                                                                  saa.data()};
  for (auto _ : state) {
    const Grain& a = gas.grains[i];
    const int cx = static_cast<int>(a.cell % gas.nx), cy = static_cast<int>(a.cell / gas.nx);
    double best = granular::detail::kInf;
    std::uint32_t partner = i;
    std::uint32_t gathered = 0;
    for (int oy = -1; oy <= 1; ++oy) {
      const int yy = (cy + oy + gas.ny) % gas.ny;
      for (int ox = -1; ox <= 1; ++ox) {
        const int xx = (cx + ox + gas.nx) % gas.nx;
        const auto c = static_cast<std::uint32_t>(yy * gas.nx + xx);
        if constexpr (kGatherFirst) {
          gathered += gas.cells.gather(c, cand.data() + gathered);
          continue;
        }
        const std::uint32_t b = gas.cells.find(c);
        const std::uint32_t m = gas.cells.block_count(b);
        candidates += m;
        if (m == 0) continue;
        if constexpr (kKernel == kBranchFree) {
          scan.scan_branchfree(a, i, gas.grains.data(), gas.cells.block_members(b), m, best, partner);
        } else {
          scan.scan(a, i, gas.grains.data(), gas.cells.block_members(b), m, best, partner);
        }
      }
    }
    if constexpr (kGatherFirst) {
      candidates += gathered;
      scan.scan_gathered(a, i, gas.grains.data(), cand.data(), gathered, scratch, best, partner);
    }
    benchmark::DoNotOptimize(best);
    benchmark::DoNotOptimize(partner);
    i = i + 1 == n ? 0 : i + 1;
  }
  state.counters["candidates_per_scan"] =
      benchmark::Counter(static_cast<double>(candidates) / static_cast<double>(state.iterations()));
}
BENCHMARK_TEMPLATE(BM_PairScan9, false, kPerCell)->Args({1000, 72})->Args({1000, 80})->Args({100000, 72});
BENCHMARK_TEMPLATE(BM_PairScan9, false, kBranchFree)->Args({1000, 72})->Args({1000, 80})->Args({100000, 72});
BENCHMARK_TEMPLATE(BM_PairScan9, false, kGathered)->Args({1000, 72})->Args({1000, 80})->Args({100000, 72});
BENCHMARK_TEMPLATE(BM_PairScan9, false, kGatheredBaseline)->Args({1000, 72})->Args({1000, 80})->Args({100000, 72});
BENCHMARK_TEMPLATE(BM_PairScan9, true, kPerCell)->Args({1000, 72});
BENCHMARK_TEMPLATE(BM_PairScan9, true, kBranchFree)->Args({1000, 72});
BENCHMARK_TEMPLATE(BM_PairScan9, true, kGathered)->Args({1000, 72});
BENCHMARK_TEMPLATE(BM_PairScan9, true, kGatheredBaseline)->Args({1000, 72});
BENCHMARK_TEMPLATE(BM_PairScan9, true, kPerCell, false)->Args({1000, 72});
BENCHMARK_TEMPLATE(BM_PairScan9, true, kGathered, false)->Args({1000, 72});
BENCHMARK_TEMPLATE(BM_PairScan9, true, kGatheredBaseline, false)->Args({1000, 72});

// The neighbourhood traffic of the event loop at large N: one 9-cell gather
// and pair scan per iteration for grains drawn at random (events fall all
// over the box, so nothing of one scan is in cache for the next), with the
// grains and the cell lists stored in row-major order (arg 1 = 0) or in the
// engine's Z order (1, detail::z_cell; grains sorted by cell in either).
void BM_ScanRandom(benchmark::State& state) {
  const auto n = static_cast<std::uint32_t>(state.range(0));
  const bool z = state.range(1) != 0;
  const Gas gas(static_cast<int>(n), 0.72);
  const auto nx = static_cast<std::uint32_t>(gas.nx), ny = static_cast<std::uint32_t>(gas.ny);
  const std::uint32_t tiles_x = (nx + granular::detail::kZTile - 1) / granular::detail::kZTile;
  const std::uint32_t tiles_y = (ny + granular::detail::kZTile - 1) / granular::detail::kZTile;
  // The cell index as the engine computes it in the walk: two table loads
  // (EngineCore::z_col, z_row), the same cost for both orders.
  std::vector<std::uint32_t> col(nx), row(ny);
  for (std::uint32_t x = 0; x < nx; ++x) col[x] = z ? granular::detail::z_cell(x, 0, tiles_x) : x;
  for (std::uint32_t y = 0; y < ny; ++y) row[y] = z ? granular::detail::z_cell(0, y, tiles_x) : y * nx;
  auto key = [&](std::uint32_t cx, std::uint32_t cy) { return col[cx] + row[cy]; };
  std::vector<std::uint32_t> order(n);
  for (std::uint32_t k = 0; k < n; ++k) order[k] = k;
  auto key_of = [&](std::uint32_t k) { return key(gas.grains[k].cell % nx, gas.grains[k].cell / nx); };
  std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) { return key_of(a) < key_of(b); });
  std::vector<Grain> grains(n);
  std::vector<std::uint32_t> cxs(n), cys(n);
  CellLists cells;
  cells.init(
      z ? std::size_t{tiles_x} * tiles_y * granular::detail::kZTile * granular::detail::kZTile : std::size_t{nx} * ny,
      n, 8);
  for (std::uint32_t k = 0; k < n; ++k) {
    grains[k] = gas.grains[order[k]];
    cxs[k] = grains[k].cell % nx;
    cys[k] = grains[k].cell / nx;
    grains[k].cell = key(cxs[k], cys[k]);
    cells.insert(grains[k].cell, k);
  }
  std::mt19937_64 rng(3);
  std::vector<std::uint32_t> draw(std::size_t{1} << 16);
  for (auto& d : draw) d = static_cast<std::uint32_t>(rng() % n);
  granular::detail::PairScan<false, true> scan{0.0, 0.0, gas.W, gas.H};
  const std::size_t room = 9 * std::size_t{8} + CellLists::kGatherCopy;
  std::vector<std::uint32_t> cand(room), sj(room);
  std::vector<double> sbb(room), sc2(room), saa(room);
  const granular::detail::PairScan<false, true>::Scratch scratch{sj.data(), sbb.data(), sc2.data(), saa.data()};
  std::size_t d = 0;
  for (auto _ : state) {
    const std::uint32_t i = draw[d];
    d = (d + 1) & (draw.size() - 1);
    double best = granular::detail::kInf;
    std::uint32_t partner = i;
    std::uint32_t gathered = 0;
    for (std::uint32_t oy = ny - 1; oy <= ny + 1; ++oy) {
      const std::uint32_t yy = (cys[i] + oy) % ny;
      for (std::uint32_t ox = nx - 1; ox <= nx + 1; ++ox) {
        gathered += cells.gather(key((cxs[i] + ox) % nx, yy), cand.data() + gathered);
      }
    }
    scan.scan_gathered(grains[i], i, grains.data(), cand.data(), gathered, scratch, best, partner);
    benchmark::DoNotOptimize(best);
    benchmark::DoNotOptimize(partner);
  }
}
BENCHMARK(BM_ScanRandom)->Args({100000, 0})->Args({100000, 1})->Args({1000000, 0})->Args({1000000, 1});

// The event loop's queue traffic: pop the earliest grain, give it a new key a
// little later (its next event), and move one other grain (its partner). The
// 4-ary heap (BM_HeapUpdate) and the calendar queue (BM_CalendarUpdate) on
// the same sequence of keys.
template <typename Queue>
void BM_QueueUpdate(benchmark::State& state) {
  const auto n = static_cast<std::uint32_t>(state.range(0));
  std::mt19937_64 rng(7);
  std::exponential_distribution<double> next(1.0);
  std::vector<double> keys(n);
  for (auto& k : keys) k = next(rng) * n;
  Queue queue;
  queue.build(keys);
  std::uniform_int_distribution<std::uint32_t> pick(0, n - 1);
  for (auto _ : state) {
    const auto top = queue.top();
    queue.update(top.id, top.key + next(rng) * n * 0.5);
    const std::uint32_t j = pick(rng);
    queue.update(j, top.key + next(rng) * n * 0.5);
  }
  state.SetItemsProcessed(state.iterations() * 2);
}
void BM_HeapUpdate(benchmark::State& state) { BM_QueueUpdate<EventHeap>(state); }
void BM_CalendarUpdate(benchmark::State& state) { BM_QueueUpdate<CalendarQueue>(state); }
BENCHMARK(BM_HeapUpdate)->Arg(1000)->Arg(10000)->Arg(100000)->Arg(1000000);
BENCHMARK(BM_CalendarUpdate)->Arg(1000)->Arg(10000)->Arg(100000)->Arg(1000000);

// A cell crossing's list traffic: remove a grain from its cell, insert it in
// the next, in the dense and the sparse storage (arg 1: 0 dense, 1 sparse).
void BM_CellMove(benchmark::State& state) {
  const auto n = static_cast<std::uint32_t>(state.range(0));
  const bool sparse = state.range(1) != 0;
  const std::size_t ncell = sparse ? 1000 * static_cast<std::size_t>(n) : n;
  CellLists cells;
  cells.init(ncell, n, 8);
  std::vector<std::uint32_t> at(n);
  for (std::uint32_t i = 0; i < n; ++i) {
    at[i] = static_cast<std::uint32_t>((static_cast<std::size_t>(i) * (ncell / n)) % ncell);
    cells.insert(at[i], i);
  }
  std::uint32_t i = 0;
  for (auto _ : state) {
    cells.remove(at[i], i);
    at[i] = static_cast<std::uint32_t>((at[i] + 1) % ncell);
    cells.insert(at[i], i);
    i = i + 1 == n ? 0 : i + 1;
  }
  state.counters["bytes_per_grain"] = static_cast<double>(cells.bytes()) / n;
}
BENCHMARK(BM_CellMove)->Args({10000, 0})->Args({10000, 1});

}  // namespace

BENCHMARK_MAIN();
