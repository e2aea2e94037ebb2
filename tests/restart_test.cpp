// Checkpoint / restart and reproducibility.
//   - A run of N + M collisions and a run of N collisions, checkpointed,
//     restored with Engine::from_checkpoint and continued for M, end in the
//     same bits: state_hash(), every byte of snapshot(), and every counter.
//   - The same seed gives the same bits in two engines; another seed does not.
//   - write_checkpoint is atomic: it writes PATH.tmp and renames it, so no
//     PATH.tmp is left behind (after a failed write either), and a write that
//     fails leaves the previous checkpoint at PATH intact and loadable.
//   - from_checkpoint refuses a missing file, a truncated checkpoint, a text
//     file and an HDF5 file that is not a checkpoint, with a std::runtime_error
//     that names the file.
#include <hdf5.h>
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <ostream>
#include <stdexcept>
#include <string>
#include <vector>

#include "granular/checkpoint.hpp"
#include "granular/granular.hpp"

namespace {

using namespace granular;
namespace fs = std::filesystem;

std::string scene_path(const std::string& name) { return std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/" + name; }

// A per-test file name in gtest's temporary directory (ctest runs tests in
// parallel processes, so names must not collide).
std::string temp_path(const std::string& stem) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = std::string(info->test_suite_name()) + "_" + info->name() + "_" + stem;
  for (char& c : name) {
    if (c == '/') c = '_';
  }
  return (fs::path(::testing::TempDir()) / name).string();
}

template <typename T>
bool same_bytes(const std::vector<T>& a, const std::vector<T>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0;
}

// Every bit of two engines' observable state.
void expect_identical(const Engine& a, const Engine& b) {
  EXPECT_EQ(a.state_hash(), b.state_hash());
  const Snapshot sa = a.snapshot(), sb = b.snapshot();
  EXPECT_EQ(std::memcmp(&sa.time, &sb.time, sizeof sa.time), 0) << sa.time << " vs " << sb.time;
  EXPECT_EQ(sa.collisions, sb.collisions);
  EXPECT_TRUE(same_bytes(sa.r, sb.r));
  EXPECT_TRUE(same_bytes(sa.v, sb.v));
  EXPECT_TRUE(same_bytes(sa.radius, sb.radius));
  EXPECT_TRUE(same_bytes(sa.mass, sb.mass));
  const Counters &ca = a.counters(), &cb = b.counters();
  EXPECT_EQ(ca.events, cb.events);
  EXPECT_EQ(ca.collisions, cb.collisions);
  EXPECT_EQ(ca.wall_collisions, cb.wall_collisions);
  EXPECT_EQ(ca.sieve_reflections, cb.sieve_reflections);
  EXPECT_EQ(ca.sieve_escapes, cb.sieve_escapes);
  EXPECT_EQ(ca.cell_crossings, cb.cell_crossings);
  EXPECT_EQ(ca.stale_events, cb.stale_events);
  EXPECT_EQ(ca.samples, cb.samples);
  EXPECT_EQ(ca.syncs, cb.syncs);
  EXPECT_EQ(ca.elastic_by_model, cb.elastic_by_model);
  EXPECT_EQ(std::memcmp(&ca.energy_dissipated, &cb.energy_dissipated, sizeof(double)), 0)
      << ca.energy_dissipated << " vs " << cb.energy_dissipated;
}

struct RestartCase {
  const char* scene;
  std::uint64_t n, m;  // collisions before and after the checkpoint
};
void PrintTo(const RestartCase& c, std::ostream* os) { *os << c.scene << ", " << c.n << " + " << c.m << " collisions"; }

class Restart : public ::testing::TestWithParam<RestartCase> {};

TEST_P(Restart, ContinuationIsBitIdentical) {
  const RestartCase& rc = GetParam();
  Scene s = load_scene(scene_path(rc.scene));
  // Re-synchronise often so that the checkpoint falls between two syncs and
  // the restored run has to continue the sync schedule.
  s.sync_every = 20'000;
  const double sample = 0.37;  // the sample schedule is part of the state too

  Engine straight(s);
  straight.set_sample_interval(sample);
  ASSERT_EQ(straight.run({.collisions = rc.n + rc.m}).reason, StopReason::kCollisions);

  Engine first(s);
  first.set_sample_interval(sample);
  ASSERT_EQ(first.run({.collisions = rc.n}).reason, StopReason::kCollisions);
  const std::string path = temp_path("checkpoint.h5");
  granular::write_checkpoint(first, path);
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  Engine resumed = granular::read_checkpoint(path);
  expect_identical(first, resumed);  // the restored state is the written state
  ASSERT_EQ(resumed.run({.collisions = rc.m}).reason, StopReason::kCollisions);
  expect_identical(straight, resumed);
  // Writing a checkpoint does not perturb the engine that wrote it.
  ASSERT_EQ(first.run({.collisions = rc.m}).reason, StopReason::kCollisions);
  expect_identical(straight, first);
  // The case exercised what it should: syncs after the restart, and for the
  // chute injections (generator state) on both sides of it.
  EXPECT_GT(resumed.counters().syncs, 0u);
  if (s.has_injection()) {
    EXPECT_GT(straight.counters().sieve_escapes, 0u);
  }
  fs::remove(path);
}

INSTANTIATE_TEST_SUITE_P(Scenes, Restart,
                         ::testing::Values(RestartCase{"chute-w50-mu0.9-p0.5.toml", 400'000, 400'000},
                                           RestartCase{"periodic-elastic.toml", 200'000, 200'000},
                                           RestartCase{"box-inelastic.toml", 100'000, 100'000}),
                         [](const auto& info) {
                           const std::string name = info.param.scene;
                           return name.substr(0, name.find('-'));
                         });

TEST(Reproducibility, SameSeedSameBitsOtherSeedOtherBits) {
  Scene s = load_scene(scene_path("chute-w50-mu0.9-p0.5.toml"));
  Engine a(s), b(s);
  a.run({.collisions = 300'000});
  b.run({.collisions = 300'000});
  expect_identical(a, b);
  s.seed += 1;
  Engine c(s);
  c.run({.collisions = 300'000});
  EXPECT_NE(a.state_hash(), c.state_hash());
  const Snapshot sa = a.snapshot(), sc = c.snapshot();
  EXPECT_FALSE(same_bytes(sa.v, sc.v));
}

// Expects f() to throw a std::runtime_error whose message names `path`.
template <typename F>
void expect_error_naming(F&& f, const std::string& path, const char* what) {
  try {
    f();
    ADD_FAILURE() << what << ": no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << what << ": " << e.what();
  } catch (...) {
    ADD_FAILURE() << what << ": not a std::runtime_error";
  }
}

TEST(Checkpoint, WriteIsAtomic) {
  const Scene s = load_scene(scene_path("box-inelastic.toml"));
  Engine e(s);
  e.run({.collisions = 20'000});
  const std::string path = temp_path("atomic.h5");
  const std::string tmp = path + ".tmp";
  fs::remove_all(tmp);
  granular::write_checkpoint(e, path);
  EXPECT_TRUE(fs::exists(path));
  EXPECT_FALSE(fs::exists(tmp));
  const std::uint64_t old_hash = e.state_hash();

  // Make the next write fail before its rename: PATH.tmp cannot be created
  // while a directory of that name is in the way.
  e.run({.collisions = 20'000});
  ASSERT_NE(e.state_hash(), old_hash);
  fs::create_directory(tmp);
  expect_error_naming([&] { granular::write_checkpoint(e, path); }, tmp, "write over a blocked PATH.tmp");
  // The previous checkpoint is still there, whole: it loads, with the old state.
  EXPECT_EQ(granular::read_checkpoint(path).state_hash(), old_hash);
  fs::remove_all(tmp);

  // A successful write replaces it and leaves no temporary behind.
  granular::write_checkpoint(e, path);
  EXPECT_FALSE(fs::exists(tmp));
  EXPECT_EQ(granular::read_checkpoint(path).state_hash(), e.state_hash());
  fs::remove(path);
}

// A write that fails after PATH.tmp was created must not leave PATH.tmp
// behind either (engine bug at the time of writing: write_checkpoint throws
// on the failed rename, or on any HDF5 error after H5Fcreate, without
// removing the temporary file). Here the rename fails because PATH is a
// non-empty directory.
TEST(Checkpoint, FailedWriteLeavesNoTemporary) {
  const Scene s = load_scene(scene_path("box-inelastic.toml"));
  Engine e(s);
  e.run({.collisions = 1000});
  const std::string path = temp_path("blocked.h5");
  const std::string tmp = path + ".tmp";
  fs::remove_all(path);
  fs::remove_all(tmp);
  fs::create_directories(fs::path(path) / "occupied");
  expect_error_naming([&] { granular::write_checkpoint(e, path); }, path, "rename onto a directory");
  EXPECT_FALSE(fs::exists(tmp)) << tmp << " was left behind by the failed write";
  fs::remove_all(path);
  fs::remove_all(tmp);
}

TEST(Checkpoint, BadFilesAreRefusedWithTheirName) {
  // Missing.
  const std::string missing = temp_path("missing.h5");
  fs::remove(missing);
  expect_error_naming([&] { granular::read_checkpoint(missing); }, missing, "missing file");

  // Truncated: the first half of a real checkpoint's bytes.
  const Scene s = load_scene(scene_path("box-inelastic.toml"));
  Engine e(s);
  e.run({.collisions = 1000});
  const std::string good = temp_path("good.h5");
  granular::write_checkpoint(e, good);
  std::vector<char> bytes;
  {
    std::ifstream in(good, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  ASSERT_GT(bytes.size(), 1000u);
  const std::string truncated = temp_path("truncated.h5");
  {
    std::ofstream out(truncated, std::ios::binary);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  }
  expect_error_naming([&] { granular::read_checkpoint(truncated); }, truncated, "truncated checkpoint");

  // A text file.
  const std::string text = temp_path("text.h5");
  std::ofstream(text) << "x y vx vy diameter\n0 1 0 0 2\n";
  expect_error_naming([&] { granular::read_checkpoint(text); }, text, "text file");

  // A valid HDF5 file that is not a checkpoint (one dataset, no format tag).
  const std::string other = temp_path("other.h5");
  {
    const hid_t f = H5Fcreate(other.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    ASSERT_GE(f, 0);
    const hsize_t dims[1] = {3};
    const double values[3] = {1, 2, 3};
    const hid_t sp = H5Screate_simple(1, dims, nullptr);
    const hid_t d = H5Dcreate2(f, "x", H5T_NATIVE_DOUBLE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, values);
    H5Dclose(d);
    H5Sclose(sp);
    H5Fclose(f);
  }
  expect_error_naming([&] { granular::read_checkpoint(other); }, other, "HDF5 file without the checkpoint format");

  // The untouched checkpoint still loads (the failures above are the files' fault).
  EXPECT_EQ(granular::read_checkpoint(good).state_hash(), e.state_hash());
  for (const auto& p : {good, truncated, text, other}) fs::remove(p);
}

// A grain whose record names another cell than the one listing it: the
// engine would throw "grain missing from its cell (engine bug)" at its first
// move (found by tests/fuzz/fuzz_checkpoint). Refused on load, naming the cell.
TEST(Checkpoint, CellListsThatDisagreeWithTheGrainsAreRefused) {
  // A state whose grain records name another cell than the one that lists
  // them (what a forged checkpoint with a valid checksum could hold) is
  // refused at restore with one line naming the cell, never left to the
  // event loop.
  const Scene s = load_scene(scene_path("box-inelastic.toml"));
  Engine e(s);
  e.run({.collisions = 1000});
  EngineState st = e.capture_state();
  ASSERT_FALSE(st.cell.empty());
  st.cell[0] = st.cell[0] == 0 ? 1 : 0;  // another cell of the grid, in range
  try {
    Engine::restore(s, st, "forged state");
    ADD_FAILURE() << "a state with inconsistent cell lists was restored";
  } catch (const std::runtime_error& err) {
    const std::string m = err.what();
    EXPECT_NE(m.find("forged state"), std::string::npos) << m;
    EXPECT_NE(m.find("cell"), std::string::npos) << m;
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
  }
}

}  // namespace
