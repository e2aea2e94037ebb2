// The cells' Z order and the per-grain tie rank (engine_core.hpp,
// docs/performance.md, "The engine at large N"):
//   - the Z-order cell index is a bijection of the grid onto indices below the
//     (padded) cell count, inverted by cell_x / cell_y, and the row-major
//     conversions are each other's inverse;
//   - the heap and the pair scan break exact ties by rank, not by slot (also
//     the engine's heap after the grains are moved into the Z order);
//   - a periodic gas and the W = 50 chute, re-synchronised every few thousand
//     events, run to the same bits in row-major and in Z order (the order
//     forced through GRANULAR_CELL_ORDER), and capture the same state arrays
//     (the checkpoint the row-major engine writes);
//   - a state captured in one order continues in the other to the bits of an
//     uninterrupted run.
#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
#include <memory>
#include <set>
#include <string>
#include <type_traits>
#include <vector>

#include "engine_core.hpp"
#include "granular/engine_state.hpp"
#include "granular/granular.hpp"
#include "pair_scan.hpp"

namespace {

using namespace granular;

// Sets GRANULAR_CELL_ORDER for the engines built in its scope.
class CellOrder {
 public:
  explicit CellOrder(const char* order) { ::setenv("GRANULAR_CELL_ORDER", order, 1); }
  ~CellOrder() { ::unsetenv("GRANULAR_CELL_ORDER"); }
  CellOrder(const CellOrder&) = delete;
  CellOrder& operator=(const CellOrder&) = delete;
};

Scene gas(int n, double side) {
  Scene s = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/periodic-elastic.toml");
  s.grains = n;
  s.width = side;
  s.height = side;
  s.sync_every = 3001;  // many re-synchronisations (each one reorders the grains)
  return s;
}

Scene chute() {
  Scene s = load_scene(std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/chute-w50-mu0.9-p0.5.toml");
  s.sync_every = 4999;
  return s;
}

template <typename T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}

void expect_same_state(const Engine& a, const Engine& b) {
  EXPECT_EQ(a.state_hash(), b.state_hash());
  EXPECT_EQ(a.counters().events, b.counters().events);
  EXPECT_EQ(a.counters().collisions, b.counters().collisions);
  const Snapshot sa = a.snapshot(), sb = b.snapshot();
  EXPECT_TRUE(same_bytes(sa.r, sb.r));
  EXPECT_TRUE(same_bytes(sa.v, sb.v));
  const EngineState x = a.capture_state(), y = b.capture_state();
  visit_arrays(x, [&](const char* name, const auto& v) {
    bool found = false;
    visit_arrays(y, [&](const char* other, const auto& w) {
      if constexpr (std::is_same_v<decltype(v), decltype(w)>) {
        if (std::strcmp(name, other) == 0) {
          found = true;
          EXPECT_TRUE(same_bytes(v, w)) << "state array " << name << " differs";
        }
      }
    });
    EXPECT_TRUE(found) << name;
  });
}

TEST(CellOrder, ZOrderIndexIsABijectionInvertedByCellXY) {
  const CellOrder z("z");
  const Scene s = gas(200, 203.0);  // 101 x 101 cells: tiles cut at both edges
  auto core = make_core(s);
  core->scene = s;
  core->init_cells(200);
  ASSERT_TRUE(core->zorder);
  std::set<std::uint32_t> seen;
  for (int cy = 0; cy < core->ny; ++cy) {
    for (int cx = 0; cx < core->nx; ++cx) {
      const std::uint32_t c = core->cell_at(cx, cy);
      ASSERT_LT(c, core->cells.cells());
      ASSERT_EQ(c, detail::z_cell(static_cast<std::uint32_t>(cx), static_cast<std::uint32_t>(cy), core->tiles_x));
      ASSERT_EQ(core->cell_x(c), cx);
      ASSERT_EQ(core->cell_y(c), cy);
      const std::uint32_t r = static_cast<std::uint32_t>(cy) * static_cast<std::uint32_t>(core->nx) + cx;
      ASSERT_EQ(core->cell_to_rowmajor(c), r);
      ASSERT_EQ(core->cell_from_rowmajor(r), c);
      seen.insert(c);
    }
  }
  EXPECT_EQ(seen.size(), static_cast<std::size_t>(core->nx) * static_cast<std::size_t>(core->ny));
  // Within a tile the four cells of each aligned 2 x 2 block are consecutive.
  EXPECT_EQ(core->cell_at(1, 0), core->cell_at(0, 0) + 1);
  EXPECT_EQ(core->cell_at(0, 1), core->cell_at(0, 0) + 2);
  EXPECT_EQ(core->cell_at(1, 1), core->cell_at(0, 0) + 3);
}

TEST(CellOrder, SmallGridsStayRowMajorUnlessForced) {
  const CellOrder automatic("auto");  // neither "row" nor "z": the engine's choice
  const Scene s = gas(200, 203.0);
  auto core = make_core(s);
  core->scene = s;
  core->init_cells(200);
  EXPECT_FALSE(core->zorder);  // 10201 cells, below EngineCore::kZOrderMinCells
  EXPECT_EQ(core->cell_at(3, 2), 2u * static_cast<std::uint32_t>(core->nx) + 3u);
}

TEST(CellOrder, HeapBreaksTiesByRank) {
  detail::EventHeap heap;
  const std::vector<double> keys = {1.0, 2.0, 1.0, 1.0, 0.5};
  const std::vector<std::uint32_t> rank = {3, 4, 0, 1, 2};
  heap.build(keys, rank.data());
  std::vector<std::uint32_t> popped;
  for (int k = 0; k < 5; ++k) {
    popped.push_back(heap.top().id);
    heap.update(heap.top().id, detail::kInf);
  }
  // 0.5 first, then the three at 1.0 by rank (slots 2, 3, 0), then 2.0.
  EXPECT_EQ(popped, (std::vector<std::uint32_t>{4, 2, 3, 0, 1}));
}

TEST(CellOrder, PairScanBreaksTiesByRank) {
  detail::PairScan<false, false> k;
  const std::vector<std::uint32_t> rank = {2, 0, 1};
  k.rank = rank.data();
  double best = 5.0;
  std::uint32_t partner = 0;               // rank 2
  k.keep_earliest(5.0, 2, best, partner);  // rank 1 < 2: wins the tie
  EXPECT_EQ(partner, 2u);
  k.keep_earliest(5.0, 0, best, partner);  // rank 2 > 1: loses
  EXPECT_EQ(partner, 2u);
  k.keep_earliest(5.0, 1, best, partner);  // rank 0: wins
  EXPECT_EQ(partner, 1u);
  k.rank = nullptr;  // no ranks: the slot decides
  k.keep_earliest(5.0, 0, best, partner);
  EXPECT_EQ(partner, 0u);
}

TEST(CellOrder, EngineHeapPopsTiesInRankOrderAfterTheZLayout) {
  // One grain per cell in row-major order (so grain k has rank k), moved
  // into the Z order; every pending event at the same time: the heap must
  // pop them by rank, not by their new slots.
  const CellOrder z("z");
  const Scene s = gas(64, 40.0);  // 20 x 20 cells
  auto core = make_core(s);
  core->scene = s;
  const std::uint32_t n = 64;
  core->grains.assign(n, {});
  core->init_cells(n);
  ASSERT_TRUE(core->zorder);
  for (std::uint32_t k = 0; k < n; ++k) {
    auto& a = core->grains[k];
    a.x = core->x0 + (k % 8 + 0.5) * core->cell_w;
    a.y = (k / 8 + 0.5) * core->cell_h;
    core->cell_insert(k, core->cell_of(a.x, a.y));
  }
  core->pending.assign(n, {});
  core->grain_id.resize(n);
  for (std::uint32_t k = 0; k < n; ++k) core->grain_id[k] = k;
  core->t_last.assign(n, -detail::kInf);
  core->streak_start.assign(n, 0.0);
  core->streak.assign(n, 0);
  core->init_rank();
  core->init_rest();
  core->apply_layout();
  std::uint32_t moved = 0;
  for (std::uint32_t i = 0; i < n; ++i) moved += core->rank[i] != i;
  ASSERT_GT(moved, 0u);  // the Z order stores them differently
  for (auto& e : core->pending) e.t_bound = 1.0;
  core->rebuild_heap();
  for (std::uint32_t k = 0; k < n; ++k) {
    const auto top = core->heap.top();
    ASSERT_EQ(top.key, 1.0);
    EXPECT_EQ(core->rank[top.id], k);
    EXPECT_EQ(core->grain_id[top.id], k);
    core->heap.update(top.id, 2.0);
  }
}

void run_both_orders(const Scene& s, std::uint64_t collisions) {
  RunLimits lim;
  lim.collisions = collisions;
  Engine row = [&] {
    const CellOrder o("row");
    return Engine(s);
  }();
  Engine z = [&] {
    const CellOrder o("z");
    return Engine(s);
  }();
  row.run(lim);
  z.run(lim);
  ASSERT_GT(z.counters().syncs, 3u);
  expect_same_state(row, z);
}

TEST(CellOrder, PeriodicGasRunsToTheSameBitsInBothOrders) { run_both_orders(gas(3000, 220.0), 60000); }

TEST(CellOrder, ChuteRunsToTheSameBitsInBothOrders) { run_both_orders(chute(), 40000); }

TEST(CellOrder, StateCapturedInOneOrderContinuesInTheOther) {
  const Scene s = gas(3000, 220.0);
  RunLimits half;
  half.collisions = 25000;
  Engine whole(s);  // row-major: the reference, uninterrupted
  whole.run(half);
  whole.run(half);
  for (const char* first : {"row", "z"}) {
    const char* second = std::strcmp(first, "row") == 0 ? "z" : "row";
    Engine a = [&] {
      const CellOrder o(first);
      return Engine(s);
    }();
    a.run(half);
    const EngineState st = a.capture_state();
    Engine b = [&] {
      const CellOrder o(second);
      return Engine::restore(s, st, "test");
    }();
    b.run(half);
    expect_same_state(whole, b);
  }
}

}  // namespace
