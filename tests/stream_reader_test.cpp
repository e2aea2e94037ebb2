// Event streams, the reader (granular/stream.hpp, docs/format.md): bad
// input: truncated, not HDF5, another kind of file, another format version,
// a dataset missing, a corrupt chunk, an impossible value: one error line
// naming the file and the object; up_to_last_valid stops at the last valid
// event instead, and says so.

#include <fcntl.h>
#include <gtest/gtest.h>
#include <hdf5.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "granular/checkpoint.hpp"
#include "granular/granular.hpp"
#include "granular/stream.hpp"
#include "stream_test_util.hpp"

namespace {

using namespace stream_test;

// --- bad input -----------------------------------------------------------------

// Expects opening (or replaying) `path` to fail with one line naming the
// file and containing `what`.
void expect_stream_error(const std::string& path, const std::string& what, bool on_open = true) {
  try {
    StreamReader s(path);
    ASSERT_FALSE(on_open) << path << " opened";
    Capture c;
    s.replay({&c});
    FAIL() << path << ": replay succeeded, expected an error containing '" << what << "'";
  } catch (const StreamError& e) {
    const std::string m = e.what();
    EXPECT_EQ(m.find('\n'), std::string::npos) << m;
    EXPECT_EQ(m.rfind(path + ": ", 0), 0u) << m;
    EXPECT_NE(m.find(what), std::string::npos) << m;
  }
}

void set_attr_int2(const std::string& path, const char* object, const char* name, int a, int b) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
  ASSERT_GE(f, 0);
  const hid_t o = H5Oopen(f, object, H5P_DEFAULT);
  const hid_t at = H5Aopen(o, name, H5P_DEFAULT);
  const int v[2] = {a, b};
  EXPECT_GE(H5Awrite(at, H5T_NATIVE_INT, v), 0);
  H5Aclose(at);
  H5Oclose(o);
  H5Fclose(f);
}

TEST(BadInput, MissingTruncatedTextAndOtherFiles) {
  const std::string good = small_stream("good.h5");
  expect_stream_error(temp_path("no-such.h5"), "cannot open (no such file)");
  // Truncated: the first half of the bytes.
  const std::string truncated = temp_path("truncated.h5");
  fs::copy_file(good, truncated, fs::copy_options::overwrite_existing);
  fs::resize_file(truncated, fs::file_size(good) / 2);
  expect_stream_error(truncated, "cannot open (truncated or corrupt HDF5 file)");
  // Not HDF5.
  const std::string text = temp_path("text.h5");
  std::ofstream(text) << "time kind i j\n0 0 1 2\n";
  expect_stream_error(text, "not an HDF5 file");
  // A checkpoint.
  const std::string checkpoint = temp_path("checkpoint.h5");
  granular::write_checkpoint(Engine(load_scene(kChute)), checkpoint);
  expect_stream_error(checkpoint, "this is a checkpoint, not an event stream: `granular run --resume");
  // Another HDF5 file.
  const std::string other = temp_path("other.h5");
  {
    const hid_t f = H5Fcreate(other.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    const hid_t g = H5Gcreate2(f, "data", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Gclose(g);
    H5Fclose(f);
  }
  expect_stream_error(other, "not a granular stream (no /h5md group");
  // The good one is fine.
  StreamReader s(good);
  EXPECT_TRUE(s.verify().ok);
}

// A stream whose superblock still says it is open for writing (here: the
// image of a file open read-write, taken before its close; found by
// tests/fuzz/fuzz_stream). Opening falls back to SWMR reading, where HDF5
// retried the metadata read 100 times with growing sleeps: `granular info`
// sat in nanosleep for minutes. Now a few attempts, then the refusal.
TEST(BadInput, AFileStillFlaggedOpenForWritingIsRefusedAtOnce) {
  const std::string good = small_stream("flag-source.h5");
  std::vector<char> bytes;
  {
    std::ifstream in(good, std::ios::binary);
    bytes.assign(std::istreambuf_iterator<char>(in), {});
  }
  const std::string flagged = temp_path("flagged.h5");
  {
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
    H5Pset_fapl_core(fapl, 1 << 20, 0);
    H5Pset_file_image(fapl, bytes.data(), bytes.size());
    const hid_t f = H5Fopen("flag-image.h5", H5F_ACC_RDWR, fapl);
    H5Pclose(fapl);
    ASSERT_GE(f, 0);
    const ssize_t n = H5Fget_file_image(f, nullptr, 0);
    ASSERT_GT(n, 0);
    std::vector<char> image(static_cast<std::size_t>(n));
    ASSERT_EQ(H5Fget_file_image(f, image.data(), image.size()), n);
    H5Fclose(f);
    std::ofstream(flagged, std::ios::binary).write(image.data(), n);
  }
  const auto t0 = std::chrono::steady_clock::now();
  expect_stream_error(flagged, "cannot open (truncated or corrupt HDF5 file)");
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_LT(seconds, 10.0) << "opening a flagged file took " << seconds << " s";
}

TEST(BadInput, WrongVersionMissingDatasetAndWrongCreator) {
  const std::string v3 = small_stream("v3.h5");
  set_attr_int2(v3, "/h5md/modules/granular_events", "version", 3, 0);
  expect_stream_error(v3, "/h5md/modules/granular_events: format version 3.0 not supported");

  const std::string missing = small_stream("missing.h5");
  {
    const hid_t f = H5Fopen(missing.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    ASSERT_GE(f, 0);
    EXPECT_GE(H5Ldelete(f, "/events/time", H5P_DEFAULT), 0);
    H5Fclose(f);
  }
  expect_stream_error(missing, "/events/time: dataset missing");

  const std::string lammps = small_stream("lammps.h5");
  {
    const hid_t f = H5Fopen(lammps.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    const hid_t g = H5Gopen2(f, "/h5md/creator", H5P_DEFAULT);
    H5Adelete(g, "name");
    const hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, 7);
    const hid_t sp = H5Screate(H5S_SCALAR);
    const hid_t a = H5Acreate2(g, "name", t, sp, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, t, "lammps");
    H5Aclose(a);
    H5Sclose(sp);
    H5Tclose(t);
    H5Gclose(g);
    H5Fclose(f);
  }
  expect_stream_error(lammps, "not a granular stream (h5md/creator name is 'lammps'");
}

// The file offset and size of the chunk of /events/<column> that starts at `row`.
std::pair<haddr_t, hsize_t> chunk_location(const std::string& path, const std::string& column, hsize_t row) {
  const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  const hid_t d = H5Dopen2(f, ("/events/" + column).c_str(), H5P_DEFAULT);
  const hsize_t offset[2] = {row, 0};
  unsigned mask = 0;
  haddr_t addr = 0;
  hsize_t size = 0;
  H5Dget_chunk_info_by_coord(d, offset, &mask, &addr, &size);
  H5Dclose(d);
  H5Fclose(f);
  return {addr, size};
}

void damage(const std::string& path, haddr_t at, std::size_t n) {
  std::fstream io(path, std::ios::in | std::ios::out | std::ios::binary);
  io.seekp(static_cast<std::streamoff>(at));
  for (std::size_t k = 0; k < n; ++k) io.put(static_cast<char>(0xA5 ^ k));
}

TEST(BadInput, ACorruptChunkIsAnErrorOrAnAnnouncedStop) {
  for (int compression : {0, 1}) {
    SCOPED_TRACE("compression " + std::to_string(compression));
    const std::string path =
        small_stream("corrupt" + std::to_string(compression) + ".h5", {.compression = compression});
    const std::uint64_t rows = StreamReader(path).info().events;
    // Damage the third chunk of v2_after (rows 8192..12287).
    const auto [at, size] = chunk_location(path, "v2_after", 8192);
    ASSERT_GT(size, 100u);
    damage(path, at + size / 2, 16);
    expect_stream_error(path, "/events/v2_after: rows 8192..", false);
    StreamReader s(path);
    const StreamCheck check = s.verify();
    EXPECT_FALSE(check.ok);
    ASSERT_FALSE(check.problems.empty());
    EXPECT_NE(check.problems.front().find("/events/v2_after"), std::string::npos) << check.problems.front();
    // Asked for: everything up to the last valid event, and a warning.
    Capture c;
    const ReplayResult res = s.replay({&c}, {.up_to_last_valid = true});
    EXPECT_TRUE(res.stopped_early);
    EXPECT_EQ(res.end_event, 8192u);
    EXPECT_EQ(c.rows.size(), 8192u);
    EXPECT_NE(res.warning.find("up to the last valid event"), std::string::npos) << res.warning;
    EXPECT_LT(res.end_event, rows);
    // granular info: the report, then one error line, exit 1.
    const std::string err = temp_path("info.err");
    const int status = std::system(("'" + kTool + "' info '" + path + "' >/dev/null 2>'" + err + "'").c_str());
    EXPECT_EQ(WEXITSTATUS(status), 1);
    std::ifstream in(err);
    std::string line, rest;
    std::getline(in, line);
    EXPECT_EQ(line.rfind("granular info: " + path, 0), 0u) << line;
    EXPECT_FALSE(std::getline(in, rest)) << rest;
  }
}

TEST(BadInput, AnImpossibleValueNamesTheEvent) {
  const std::string path = small_stream("impossible.h5");
  {
    const hid_t f = H5Fopen(path.c_str(), H5F_ACC_RDWR, H5P_DEFAULT);
    const hid_t d = H5Dopen2(f, "/events/kind", H5P_DEFAULT);
    const hid_t fs = H5Dget_space(d);
    const hsize_t at[1] = {1234}, one[1] = {1};
    H5Sselect_hyperslab(fs, H5S_SELECT_SET, at, nullptr, one, nullptr);
    const hid_t ms = H5Screate_simple(1, one, nullptr);
    const std::uint8_t nine = 9;
    EXPECT_GE(H5Dwrite(d, H5T_NATIVE_UINT8, ms, fs, H5P_DEFAULT, &nine), 0);
    H5Sclose(ms);
    H5Sclose(fs);
    H5Dclose(d);
    H5Fclose(f);
  }
  expect_stream_error(path, "/events: event 1234: kind 9 is not 0..4", false);
  StreamReader s(path);
  Capture c;
  const ReplayResult res = s.replay({&c}, {.up_to_last_valid = true});
  EXPECT_TRUE(res.stopped_early);
  EXPECT_EQ(c.rows.size(), 1234u);
  // Re-simulation notices it too: the stream no longer follows from its state.
  Capture r;
  try {
    s.replay({&r}, {.mode = ReplayMode::kResimulate});
    FAIL() << "re-simulation accepted a modified stream";
  } catch (const StreamError& e) {
    EXPECT_NE(std::string(e.what()).find("event 1234: re-simulation gives"), std::string::npos) << e.what();
  }
}

}  // namespace
