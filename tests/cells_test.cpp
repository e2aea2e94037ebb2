// The engine's cell lists (docs/performance.md, "Cell lists"):
//   - the dense and the sparse storage give every cell the same members in
//     the same order after the same inserts and removes (a seeded random
//     sequence), so the storage never changes a trajectory;
//   - a chute on each side of the dense/sparse threshold (same grains, same
//     physics: nothing reaches the ceiling) runs to the same bits;
//   - a 20-grain chute 1e6 radii high runs in under 50 MB (peak resident
//     size of this test process) and writes a checkpoint of a few kB, which
//     continues bit-identically;
//   - checkpoints written before per-grain cell slots (the dense cell lists,
//     tests/data/legacy-cells-*.h5, written by the engine of that time: a
//     150-grain chute, and the same continued for 5000 collisions) still
//     load, and continue to the bits the earlier engine reached.
#include <gtest/gtest.h>
#include <sys/resource.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <map>
#include <random>
#include <vector>

#include "engine_core.hpp"
#include "granular/granular.hpp"

namespace {

using namespace granular;
namespace fs = std::filesystem;

std::string temp_path(const std::string& stem) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  return (fs::path(::testing::TempDir()) / (std::string(info->test_suite_name()) + "_" + info->name() + "_" + stem))
      .string();
}

template <typename T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

void expect_identical(const Engine& a, const Engine& b) {
  EXPECT_EQ(a.state_hash(), b.state_hash());
  const Snapshot sa = a.snapshot(), sb = b.snapshot();
  EXPECT_EQ(std::memcmp(&sa.time, &sb.time, sizeof sa.time), 0) << sa.time << " vs " << sb.time;
  EXPECT_TRUE(same_bytes(sa.r, sb.r));
  EXPECT_TRUE(same_bytes(sa.v, sb.v));
  EXPECT_EQ(a.counters().events, b.counters().events);
  EXPECT_EQ(a.counters().collisions, b.counters().collisions);
}

TEST(CellLists, DenseAndSparseListTheSameMembersInTheSameOrder) {
  constexpr std::uint32_t kCells = 5000, kGrains = 600, kCap = 6;
  detail::CellLists dense, sparse;
  dense.init(kCells, kGrains, kCap);
  sparse.init(200000, kGrains, kCap);  // > 4 cells per grain and > 65536 cells: sparse
  ASSERT_FALSE(dense.sparse());
  ASSERT_TRUE(sparse.sparse());
  std::mt19937_64 rng(12345);
  std::vector<std::uint32_t> at(kGrains, detail::CellLists::kNone);
  std::vector<std::uint32_t> count(kCells, 0);
  for (int step = 0; step < 200000; ++step) {
    const auto i = static_cast<std::uint32_t>(rng() % kGrains);
    if (at[i] != detail::CellLists::kNone) {
      ASSERT_TRUE(dense.remove(at[i], i));
      ASSERT_TRUE(sparse.remove(at[i], i));
      --count[at[i]];
      at[i] = detail::CellLists::kNone;
    }
    // Few cells in use, so cells fill up and empty again (the sparse table's
    // deletions and reinsertions are exercised).
    const auto c = static_cast<std::uint32_t>(rng() % 300);
    if (count[c] < kCap) {
      ASSERT_TRUE(dense.insert(c, i));
      ASSERT_TRUE(sparse.insert(c, i));
      ++count[c];
      at[i] = c;
    } else {
      EXPECT_FALSE(dense.insert(c, i));
      EXPECT_FALSE(sparse.insert(c, i));
    }
    if (step % 997 == 0) {
      for (std::uint32_t cc = 0; cc < 300; ++cc) {
        ASSERT_EQ(dense.count(cc), count[cc]);
        ASSERT_EQ(sparse.count(cc), count[cc]);
        for (std::uint32_t k = 0; k < count[cc]; ++k) ASSERT_EQ(dense.members(cc)[k], sparse.members(cc)[k]);
      }
      EXPECT_EQ(sparse.count(4999), 0u);
      EXPECT_EQ(sparse.members(4999), nullptr);
    }
  }
  dense.clear();
  sparse.clear();
  for (std::uint32_t cc = 0; cc < 300; ++cc) EXPECT_EQ(sparse.count(cc), 0u);
}

// A closed chute (plain floor, elastic) of 40 grains near the floor: the same
// grid of 2 x 2 cells, with 2621 or 2622 rows, stored densely (65525 cells) or
// sparsely (65550 > 65536 cells and > 4 per grain).
Scene closed_chute(int rows) {
  Scene s;
  s.name = "closed chute";
  s.source = "<cells_test>";
  s.domain = DomainKind::kChute;
  s.width = 50;
  s.height = 2.0 * rows;
  s.grains = 40;
  s.eps_d = 0;
  s.mu = 1;
  s.mu_wall = 1;
  s.sieve = false;
  s.collapse_model = CollapseModel::kNone;
  s.inject_height = 0.5 * s.height;
  s.init_temperature = 1;
  s.seed = 7;
  return s;
}

TEST(CellLists, DenseAndSparseStorageRunToTheSameBits) {
  Engine dense(closed_chute(2621)), sparse(closed_chute(2622));
  dense.run({.collisions = 20000});
  sparse.run({.collisions = 20000});
  expect_identical(dense, sparse);
  // Nothing came near the ceiling (where the two scenes differ).
  for (const Vec2& r : sparse.snapshot().r) EXPECT_LT(r.y, 1000.0);
}

TEST(CellLists, TallChuteRunsInLittleMemoryAndWritesASmallCheckpoint) {
  Scene s;  // the shipped chute's defaults, 1e6 radii high with 20 grains
  s.source = "<cells_test>";
  s.height = 1e6;
  s.inject_height = 1e6 - 50;
  s.grains = 20;
  Engine a(s);
  a.run({.events = 200000});
  const std::string ck = temp_path("tall.h5");
  a.write_checkpoint(ck);
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  EXPECT_LT(ru.ru_maxrss, 50 * 1024) << "peak resident size " << ru.ru_maxrss << " kB";
  EXPECT_LT(fs::file_size(ck), 64u * 1024u);
  Engine b = Engine::from_checkpoint(ck);
  a.run({.events = 100000});
  b.run({.events = 100000});
  expect_identical(a, b);
  fs::remove(ck);
}

TEST(CellLists, CheckpointsWithDenseCellListsStillLoadAndContinue) {
  const std::string dir = std::string(GRANULAR_SOURCE_DIR) + "/tests/data/";
  Engine a = Engine::from_checkpoint(dir + "legacy-cells-0.h5");
  const Engine b = Engine::from_checkpoint(dir + "legacy-cells-1.h5");
  a.run({.collisions = 5000});
  expect_identical(a, b);
}

}  // namespace
