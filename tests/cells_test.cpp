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
//     load, and continue to the bits the earlier engine reached: format 1
//     (no checksum) and format 2 (legacy-cells-v2-*.h5, whose checksum covers
//     the dense lists: a reordered list is refused by it);
//   - a stream of format 1.1 (dense lists in /initial/engine and in its
//     keyframes, tests/data/legacy-cells-stream-1.1.h5) re-simulates from its
//     initial state and from a keyframe to the events it recorded;
//   - the new layout: a checkpoint stores cell_slot and no dense list, its
//     checksum covers cell_slot, and a restored state whose slots do not run
//     0, 1, ... in each cell is refused naming the grain.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <sys/resource.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <functional>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "engine_core.hpp"
#include "granular/checkpoint.hpp"
#include "granular/engine_state.hpp"
#include "granular/granular.hpp"
#include "granular/stream.hpp"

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
  write_checkpoint(a, ck);
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  EXPECT_LT(ru.ru_maxrss, 50 * 1024) << "peak resident size " << ru.ru_maxrss << " kB";
  EXPECT_LT(fs::file_size(ck), 64u * 1024u);
  Engine b = read_checkpoint(ck);
  a.run({.events = 100000});
  b.run({.events = 100000});
  expect_identical(a, b);
  fs::remove(ck);
}

TEST(CellLists, CheckpointsWithDenseCellListsStillLoadAndContinue) {
  const std::string dir = std::string(GRANULAR_SOURCE_DIR) + "/tests/data/";
  Engine a = read_checkpoint(dir + "legacy-cells-0.h5");
  const Engine b = read_checkpoint(dir + "legacy-cells-1.h5");
  a.run({.collisions = 5000});
  expect_identical(a, b);
}

}  // namespace

namespace {

using namespace granular;

const std::string kData = std::string(GRANULAR_SOURCE_DIR) + "/tests/data/";

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

std::string copy_to_temp(const std::string& from, const std::string& stem) {
  const std::string to = temp_path(stem);
  fs::copy_file(from, to, fs::copy_options::overwrite_existing);
  return to;
}

bool has_link(const std::string& path, const char* name) {
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  const bool yes = H5Lexists(f, name, H5P_DEFAULT) > 0;
  H5Fclose(f);
  return yes;
}

// Reads (or, with `write`, rewrites in place) the uint32 dataset `name`.
std::vector<std::uint32_t> u32_dataset(const std::string& path, const char* name,
                                       const std::vector<std::uint32_t>* write = nullptr) {
  const hid_t f = H5Fopen(path.c_str(), write ? H5F_ACC_RDWR : H5F_ACC_RDONLY, H5P_DEFAULT);
  const hid_t d = H5Dopen2(f, name, H5P_DEFAULT);
  const hid_t sp = H5Dget_space(d);
  std::vector<std::uint32_t> v(static_cast<std::size_t>(H5Sget_simple_extent_npoints(sp)));
  if (write) {
    EXPECT_GE(H5Dwrite(d, H5T_NATIVE_UINT32, H5S_ALL, H5S_ALL, H5P_DEFAULT, write->data()), 0) << name;
    v = *write;
  } else {
    EXPECT_GE(H5Dread(d, H5T_NATIVE_UINT32, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()), 0) << name;
  }
  H5Sclose(sp);
  H5Dclose(d);
  H5Fclose(f);
  return v;
}

// The checksum and format version 1 (a checkpoint before checksums), so that
// a forged value reaches Engine::restore's own checks.
void drop_checksum(const std::string& path) {
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  const hid_t eg = H5Gopen2(f, "engine", H5P_DEFAULT);
  EXPECT_GE(H5Adelete(eg, "checksum"), 0);
  H5Gclose(eg);
  const hid_t a = H5Aopen(f, "format_version", H5P_DEFAULT);
  const std::uint64_t one = 1;
  EXPECT_GE(H5Awrite(a, H5T_NATIVE_UINT64, &one), 0);
  H5Aclose(a);
  H5Fclose(f);
}

// A cell listing two grains or more in the dense lists (cell_n, cell_m) of `path`.
std::uint32_t crowded_cell(const std::vector<std::uint32_t>& cell_n) {
  for (std::uint32_t c = 0; c < cell_n.size(); ++c) {
    if (cell_n[c] >= 2) return c;
  }
  ADD_FAILURE() << "no cell holds two grains";
  return 0;
}

TEST(CellLists, VersionTwoCheckpointsWithDenseListsVerifyTheirChecksumAndContinue) {
  // Written by the engine and io layer before cell_slot (checkpoint format 2,
  // with checksum): `granular run data/scenes/chute-w50-mu0.9-p0.5.toml
  // --scene-set grains.count=150 --scene-set domain.height=80 --scene-set
  // injection.height=60 -n 20000 --checkpoint legacy-cells-v2-0.h5`, then
  // `granular run --resume legacy-cells-v2-0.h5 -n 5000 --checkpoint legacy-cells-v2-1.h5`.
  ASSERT_TRUE(has_link(kData + "legacy-cells-v2-0.h5", "/engine/cell_m"));
  Engine a = read_checkpoint(kData + "legacy-cells-v2-0.h5");
  const Engine b = read_checkpoint(kData + "legacy-cells-v2-1.h5");
  a.run({.collisions = 5000});
  expect_identical(a, b);

  // Two members of one cell swapped: still a consistent layout (the restore
  // checks would take it), but not the order that was written: the checksum,
  // which covers the dense lists, refuses it.
  const std::string p = copy_to_temp(kData + "legacy-cells-v2-0.h5", "swapped.h5");
  const std::vector<std::uint32_t> n = u32_dataset(p, "/engine/cell_n");
  std::vector<std::uint32_t> m = u32_dataset(p, "/engine/cell_m");
  const std::size_t cell_cap = m.size() / n.size();
  const std::uint32_t c = crowded_cell(n);
  std::swap(m[c * cell_cap], m[c * cell_cap + 1]);
  u32_dataset(p, "/engine/cell_m", &m);
  const std::string msg = error_of([&] { (void)read_checkpoint(p); });
  EXPECT_NE(msg.find("checksum mismatch"), std::string::npos) << msg;

  // Without the checksum, a list naming a grain of another cell is refused by restore.
  const std::string q = copy_to_temp(kData + "legacy-cells-v2-0.h5", "foreign.h5");
  drop_checksum(q);
  std::vector<std::uint32_t> mq = u32_dataset(q, "/engine/cell_m");
  const std::vector<std::uint32_t> cell = u32_dataset(q, "/engine/cell");
  std::uint32_t other = 0;
  while (cell[other] == c) ++other;  // a grain of another cell (or waiting)
  mq[c * cell_cap] = other;
  u32_dataset(q, "/engine/cell_m", &mq);
  const std::string msg_q = error_of([&] { (void)read_checkpoint(q); });
  EXPECT_NE(msg_q.find("cell " + std::to_string(c) + " lists a grain out of range, of another cell or twice"),
            std::string::npos)
      << msg_q;
  fs::remove(p);
  fs::remove(q);
}

// Counts pair collisions (any observer would do).
struct CountPairs : Observer {
  std::uint64_t n = 0;
  std::uint32_t wants() const override { return kPairEvents; }
  void on_pair(const PairCollision&) override { ++n; }
};

TEST(CellLists, StreamsWithDenseListsInTheirStatesStillResimulate) {
  // Stream format 1.1, written before cell_slot (legacy-cells-stream-1.1.cpp
  // beside it): /initial/engine and 3 keyframes hold cell_n / cell_m.
  // Re-simulation restores an engine from one of them and checks every event
  // it makes against the recorded one, so a continuation that differs in any
  // bit fails the replay.
  StreamReader r(kData + "legacy-cells-stream-1.1.h5");
  ASSERT_EQ(r.info().version_minor, 1);
  ASSERT_EQ(r.info().keyframes, 3u);
  const std::uint64_t rows = r.info().events;
  for (const std::uint64_t from : {std::uint64_t{0}, std::uint64_t{1200}}) {  // initial state; keyframe 1 (row 1192)
    CountPairs pairs;
    ReplayOptions o;
    o.mode = ReplayMode::kResimulate;
    o.range.from_event = from;
    const ReplayResult res = r.replay({&pairs}, o);
    EXPECT_EQ(res.first_event, from);
    EXPECT_EQ(res.end_event, rows);
    EXPECT_GT(pairs.n, 0u);
  }
}

TEST(CellLists, CheckpointsStoreCellSlotsUnderTheirChecksum) {
  // The 150-grain chute (grains piled on the sieve: cells of several grains).
  Engine e = read_checkpoint(kData + "legacy-cells-v2-0.h5");
  e.run({.collisions = 1000});
  const std::string p = temp_path("slots.h5");
  write_checkpoint(e, p);
  EXPECT_TRUE(has_link(p, "/engine/cell_slot"));
  EXPECT_FALSE(has_link(p, "/engine/cell_n"));
  EXPECT_FALSE(has_link(p, "/engine/cell_m"));
  EXPECT_EQ(read_checkpoint(p).state_hash(), e.state_hash());
  // Two grains of one cell given each other's slots: a consistent layout in
  // another order, refused by the checksum.
  const std::vector<std::uint32_t> cell = u32_dataset(p, "/engine/cell");
  std::vector<std::uint32_t> slot = u32_dataset(p, "/engine/cell_slot");
  std::size_t i = 0, j = 0;
  for (std::size_t a = 0; a < cell.size() && j == 0; ++a) {
    for (std::size_t b = a + 1; b < cell.size() && j == 0; ++b) {
      if (cell[a] != 0xffffffffu && cell[b] == cell[a]) i = a, j = b;
    }
  }
  ASSERT_GT(j, 0u) << "no cell holds two grains";
  std::swap(slot[i], slot[j]);
  u32_dataset(p, "/engine/cell_slot", &slot);
  const std::string msg = error_of([&] { (void)read_checkpoint(p); });
  EXPECT_NE(msg.find("checksum mismatch"), std::string::npos) << msg;
  fs::remove(p);
}

TEST(CellLists, RestoreRefusesSlotsThatDoNotRunFromZeroInEachCell) {
  Engine e = read_checkpoint(kData + "legacy-cells-v2-0.h5");  // cells of several grains
  const Scene s = e.scene();
  const EngineState good = e.capture_state();
  EXPECT_EQ(Engine::restore(s, good, "intact").state_hash(), e.state_hash());
  // The last grain of a cell's list: with a slot beyond every cell's
  // capacity it still sorts last in its cell, and is the one named.
  const auto last_in_cell = [&](std::size_t k) {
    if (good.cell[k] == 0xffffffffu) return false;  // waiting for injection: in no cell
    for (std::size_t l = 0; l < good.cell.size(); ++l) {
      if (good.cell[l] == good.cell[k] && good.cell_slot[l] == good.cell_slot[k] + 1) return false;
    }
    return true;
  };
  std::size_t i = 0;
  while (!last_in_cell(i)) ++i;
  EngineState gap = good;
  gap.cell_slot[i] = 1000;
  std::string msg = error_of([&] { (void)Engine::restore(s, gap, "forged"); });
  EXPECT_NE(msg.find("forged: grain " + std::to_string(i) + " has cell_slot 1000 in cell"), std::string::npos) << msg;
  // Two grains of one cell with the same slot.
  EngineState twice = good;
  std::size_t a = 0;
  while (a < twice.cell.size() && (twice.cell[a] == 0xffffffffu || twice.cell_slot[a] != 1)) ++a;
  ASSERT_LT(a, twice.cell.size()) << "no cell holds two grains";
  twice.cell_slot[a] = 0;  // the slot of the first grain of its cell
  msg = error_of([&] { (void)Engine::restore(s, twice, "forged"); });
  EXPECT_NE(msg.find("has cell_slot"), std::string::npos) << msg;
  EXPECT_NE(msg.find("(slots of a cell run 0, 1, ... below"), std::string::npos) << msg;
  // The wrong length.
  EngineState shorter = good;
  shorter.cell_slot.pop_back();
  msg = error_of([&] { (void)Engine::restore(s, shorter, "forged"); });
  EXPECT_NE(msg.find("dataset cell_slot has " + std::to_string(good.grains - 1) + " values, expected " +
                     std::to_string(good.grains)),
            std::string::npos)
      << msg;
}

}  // namespace
