// Integrity of the files granular::io reads (docs/format.md, "Checkpoints" and
// "Encodings"): checkpoints carry a checksum verified on load; a restored
// state is validated like a scene's initial state; results files are checked
// for type, shape, ranges and consistency before anything uses them. Every
// case forges one thing in an otherwise valid file (or state) and expects a
// refusal that names the object.
#include <gtest/gtest.h>
#include <hdf5.h>
#include <unistd.h>

#include <cmath>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <string>
#include <vector>

#include "estimator_test_util.hpp"
#include "granular/checkpoint.hpp"
#include "granular/engine.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/io/results.hpp"
#include "granular/scene.hpp"
#include "granular/stream.hpp"

namespace {

using namespace granular;
using namespace granular::estimators;  // NOLINT(google-build-using-namespace)
namespace fs = std::filesystem;

Scene small_chute() { return granular::estimators::test::small_chute(5); }  // as in the estimator tests, another seed

std::string tmp(const std::string& name) {
  const fs::path dir = fs::path(GRANULAR_BINARY_DIR) / "io_integrity";
  fs::create_directories(dir);
  return (dir / name).string();
}

// Runs f and returns the message it throws ("" if none).
std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

#define EXPECT_REFUSED(call, ...)                                                                 \
  do {                                                                                            \
    const std::string msg_ = error_of([&] { (void)(call); });                                     \
    ASSERT_FALSE(msg_.empty()) << "accepted: " #call;                                             \
    for (const char* part : {__VA_ARGS__}) EXPECT_NE(msg_.find(part), std::string::npos) << msg_; \
  } while (0)

// --- forging helpers (plain HDF5) ---------------------------------------------------

struct File {
  hid_t id;
  explicit File(const std::string& p) : id(H5Fopen(p.c_str(), H5F_ACC_RDWR, H5P_DEFAULT)) {}
  ~File() { H5Fclose(id); }
};

// Replaces dataset `name` by one of `type` with `dims` holding `data` (native `mem`).
void replace_dataset(const std::string& path, const std::string& name, hid_t type, hid_t mem,
                     const std::vector<hsize_t>& dims, const void* data) {
  File f(path);
  ASSERT_GE(H5Ldelete(f.id, name.c_str(), H5P_DEFAULT), 0) << name;
  const hid_t sp = H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr);
  const hid_t d = H5Dcreate2(f.id, name.c_str(), type, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  ASSERT_GE(d, 0) << name;
  ASSERT_GE(H5Dwrite(d, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, data), 0);
  H5Dclose(d);
  H5Sclose(sp);
}

std::vector<double> read_doubles(const std::string& path, const std::string& name,
                                 std::vector<hsize_t>* dims_out = nullptr) {
  File f(path);
  const hid_t d = H5Dopen2(f.id, name.c_str(), H5P_DEFAULT);
  const hid_t sp = H5Dget_space(d);
  std::vector<hsize_t> dims(static_cast<std::size_t>(H5Sget_simple_extent_ndims(sp)));
  H5Sget_simple_extent_dims(sp, dims.data(), nullptr);
  const auto n = static_cast<std::size_t>(H5Sget_simple_extent_npoints(sp));
  std::vector<double> v(n);
  H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
  H5Sclose(sp);
  H5Dclose(d);
  if (dims_out) *dims_out = dims;
  return v;
}

std::vector<std::int64_t> read_ints(const std::string& path, const std::string& name) {
  std::vector<hsize_t> dims;
  File f(path);
  const hid_t d = H5Dopen2(f.id, name.c_str(), H5P_DEFAULT);
  const hid_t sp = H5Dget_space(d);
  std::vector<std::int64_t> v(static_cast<std::size_t>(H5Sget_simple_extent_npoints(sp)));
  H5Dread(d, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data());
  H5Sclose(sp);
  H5Dclose(d);
  return v;
}

void set_u64_attr(const std::string& path, const std::string& object, const char* name, std::uint64_t v) {
  File f(path);
  const hid_t o = H5Oopen(f.id, object.c_str(), H5P_DEFAULT);
  if (H5Aexists(o, name) > 0) H5Adelete(o, name);
  const hid_t sp = H5Screate(H5S_SCALAR);
  const hid_t a = H5Acreate2(o, name, H5T_STD_U64LE, sp, H5P_DEFAULT, H5P_DEFAULT);
  H5Awrite(a, H5T_NATIVE_UINT64, &v);
  H5Aclose(a);
  H5Sclose(sp);
  H5Oclose(o);
}

void set_string_attr(const std::string& path, const std::string& object, const char* name, const std::string& v) {
  File f(path);
  const hid_t o = H5Oopen(f.id, object.c_str(), H5P_DEFAULT);
  if (H5Aexists(o, name) > 0) H5Adelete(o, name);
  const hid_t t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, v.size() + 1);
  const hid_t sp = H5Screate(H5S_SCALAR);
  const hid_t a = H5Acreate2(o, name, t, sp, H5P_DEFAULT, H5P_DEFAULT);
  H5Awrite(a, t, v.c_str());
  H5Aclose(a);
  H5Sclose(sp);
  H5Tclose(t);
  H5Oclose(o);
}

void delete_attr(const std::string& path, const std::string& object, const char* name) {
  File f(path);
  const hid_t o = H5Oopen(f.id, object.c_str(), H5P_DEFAULT);
  H5Adelete(o, name);
  H5Oclose(o);
}

std::string copy_of(const std::string& from, const std::string& name) {
  const std::string to = tmp(name);
  fs::copy_file(from, to, fs::copy_options::overwrite_existing);
  return to;
}

// --- checkpoints ----------------------------------------------------------------------

class CheckpointIntegrity : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    Engine e(small_chute());
    e.run({.collisions = 3000});
    good_ = tmp("good.h5");
    write_checkpoint(e, good_);
    hash_ = e.state_hash();
  }
  static std::string good_;
  static std::uint64_t hash_;
};
std::string CheckpointIntegrity::good_;
std::uint64_t CheckpointIntegrity::hash_ = 0;

TEST_F(CheckpointIntegrity, IntactCheckpointRestoresBitIdentically) {
  EXPECT_EQ(read_checkpoint(good_).state_hash(), hash_);
}

TEST_F(CheckpointIntegrity, ValueChangedAfterWritingIsRefusedByTheChecksum) {
  const std::string p = copy_of(good_, "flipped.h5");
  std::vector<double> vx = read_doubles(p, "/engine/vx");
  vx[7] = std::nextafter(vx[7], 1e300);  // the smallest change a flipped low bit makes
  replace_dataset(p, "/engine/vx", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, {vx.size()}, vx.data());
  EXPECT_REFUSED(read_checkpoint(p), "flipped.h5", "/engine", "checksum mismatch");
}

TEST_F(CheckpointIntegrity, VersionOneWithoutChecksumStillRestoresVersionTwoDoesNot) {
  const std::string v1 = copy_of(good_, "v1.h5");
  delete_attr(v1, "/engine", "checksum");
  set_u64_attr(v1, "/", "format_version", 1);
  EXPECT_EQ(read_checkpoint(v1).state_hash(), hash_);
  const std::string v2 = copy_of(good_, "v2-nosum.h5");
  delete_attr(v2, "/engine", "checksum");
  EXPECT_REFUSED(read_checkpoint(v2), "v2-nosum.h5", "checksum missing");
  const std::string v9 = copy_of(good_, "v9.h5");
  set_u64_attr(v9, "/", "format_version", 9);
  EXPECT_REFUSED(read_checkpoint(v9), "v9.h5", "format_version 9", "newer");
}

TEST_F(CheckpointIntegrity, GrainCountThatCannotFitIsRefusedBeforeAllocating) {
  const std::string p = copy_of(good_, "huge.h5");
  set_u64_attr(p, "/scene", "grains", std::uint64_t{1} << 40);
  EXPECT_REFUSED(read_checkpoint(p), "huge.h5", "grains", "out of range");
  const std::string q = copy_of(good_, "count.h5");
  set_u64_attr(q, "/engine", "grains", 251);
  EXPECT_REFUSED(read_checkpoint(q), "count.h5", "grains = 251", "250");
}

TEST_F(CheckpointIntegrity, ArraysOfTheWrongTypeOrLengthAreRefusedNamingThem) {
  const std::string p = copy_of(good_, "type.h5");
  std::vector<double> x = read_doubles(p, "/engine/x");
  std::vector<std::int32_t> xi(x.begin(), x.end());
  replace_dataset(p, "/engine/x", H5T_STD_I32LE, H5T_NATIVE_INT32, {xi.size()}, xi.data());
  EXPECT_REFUSED(read_checkpoint(p), "type.h5", "dataset x is not floating-point");
  const std::string q = copy_of(good_, "short.h5");
  x.pop_back();
  replace_dataset(q, "/engine/x", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, {x.size()}, x.data());
  EXPECT_REFUSED(read_checkpoint(q), "short.h5", "dataset x has 249 values, expected 250");
}

// --- the restored state, validated like a scene's initial state -------------------------

class RestoreValidation : public ::testing::Test {
 protected:
  void SetUp() override {
    Engine e(scene_);
    e.run({.collisions = 3000});
    state_ = e.capture_state();
  }
  std::string refusal() {
    return error_of([&] { (void)Engine::restore(scene_, state_, "forged"); });
  }
  Scene scene_ = small_chute();
  EngineState state_;
};

TEST_F(RestoreValidation, TheCapturedStateRestores) { EXPECT_EQ(refusal(), ""); }

TEST_F(RestoreValidation, NaNPositionIsRefused) {
  state_.x[3] = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(refusal().find("forged: grain 3 has a value that is not finite"), std::string::npos) << refusal();
}

TEST_F(RestoreValidation, RadiusOutsideTheScenesRangeIsRefused) {
  state_.radius[4] = -1.0;
  EXPECT_NE(refusal().find("grain 4 has radius -1 outside (0, d_max / 2"), std::string::npos) << refusal();
  state_.radius[4] = scene_.d_max();  // twice the largest radius
  EXPECT_NE(refusal().find("grain 4 has radius"), std::string::npos) << refusal();
}

TEST_F(RestoreValidation, GrainOutsideTheDomainIsRefused) {
  std::size_t i = 0;
  while (state_.cell[i] == 0xffffffffu) ++i;  // a grain in the domain (not waiting for injection)
  state_.x[i] = scene_.width;                 // beyond the right wall at W/2
  EXPECT_NE(refusal().find("grain " + std::to_string(i) + " at ("), std::string::npos) << refusal();
  EXPECT_NE(refusal().find("lies outside the domain"), std::string::npos) << refusal();
}

TEST_F(RestoreValidation, OverlappingGrainsAreRefused) {
  // Grain b put on top of grain a (same position, velocity and local time).
  std::size_t a = 0, b = 0;
  while (state_.cell[a] == 0xffffffffu) ++a;
  b = a + 1;
  while (state_.cell[b] == 0xffffffffu) ++b;
  state_.x[b] = state_.x[a];
  state_.y[b] = state_.y[a];
  state_.vx[b] = state_.vx[a];
  state_.vy[b] = state_.vy[a];
  state_.t[b] = state_.t[a];
  EXPECT_NE(refusal().find("overlap"), std::string::npos) << refusal();
}

TEST_F(RestoreValidation, RepeatedIdIsRefused) {
  state_.id[5] = state_.id[6];
  EXPECT_NE(refusal().find("repeats the id"), std::string::npos) << refusal();
}

// --- results files ----------------------------------------------------------------------

class ResultsIntegrity : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const Scene s = small_chute();
    Engine e(s);
    e.run({.collisions = 20000});
    auto ft = make_estimator("free-times", s, {{"window", "0.25"}});
    auto st = make_estimator("stress", s, {{"window", "0.25"}});
    e.attach(ft.get());
    e.attach(st.get());
    e.run({.duration = 1.0});
    // One file per process: ctest runs each test in its own process, in
    // parallel, and each runs this set-up.
    good_ = tmp("results-" + std::to_string(getpid()) + ".h5");
    granular::io::write_results(good_, {ft.get(), st.get()});
  }
  static void TearDownTestSuite() { fs::remove(good_); }
  static std::string good_;
};
std::string ResultsIntegrity::good_;

const std::string kFt = "/estimators/free-times/state/";
const std::string kSt = "/estimators/stress/state/";

TEST_F(ResultsIntegrity, IntactFileReads) {
  const granular::io::ResultsFile f = granular::io::read_results(good_);
  ASSERT_EQ(f.estimators.size(), 2u);
  EXPECT_GT(find_array(f.estimators[0]->state(), "raw_time").size(), 0u);
}

TEST_F(ResultsIntegrity, RawTimeAsInt32IsRefused) {
  const std::string p = copy_of(good_, "raw_int32.h5");
  const std::vector<double> t = read_doubles(p, kFt + "raw_time");
  std::vector<std::int32_t> ti(t.size());
  for (std::size_t k = 0; k < t.size(); ++k) ti[k] = static_cast<std::int32_t>(1000 * t[k]);
  replace_dataset(p, kFt + "raw_time", H5T_STD_I32LE, H5T_NATIVE_INT32, {ti.size()}, ti.data());
  EXPECT_REFUSED(granular::io::read_results(p), "raw_int32.h5", "raw_time is stored as integers");
}

TEST_F(ResultsIntegrity, RawTimeTwoDimensionalOrNaNIsRefused) {
  const std::string p = copy_of(good_, "raw_2d.h5");
  std::vector<double> t = read_doubles(p, kFt + "raw_time");
  replace_dataset(p, kFt + "raw_time", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, {1, t.size()}, t.data());
  EXPECT_REFUSED(granular::io::read_results(p), "raw_2d.h5", "raw_time has 2 dimensions, expected 1");
  const std::string q = copy_of(good_, "raw_nan.h5");
  t[2] = std::numeric_limits<double>::quiet_NaN();
  replace_dataset(q, kFt + "raw_time", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, {t.size()}, t.data());
  EXPECT_REFUSED(granular::io::read_results(q), "raw_nan.h5", "raw_time[2] is not finite");
}

TEST_F(ResultsIntegrity, HugeIndicesAreRefused) {
  const std::string p = copy_of(good_, "window_index.h5");
  std::vector<std::int64_t> w = read_ints(p, kSt + "window_index");
  w.back() = std::int64_t{1} << 62;
  replace_dataset(p, kSt + "window_index", H5T_STD_I64LE, H5T_NATIVE_INT64, {w.size()}, w.data());
  EXPECT_REFUSED(granular::io::read_results(p), "window_index.h5", "window_index", "out of range");
  const std::string q = copy_of(good_, "raw_grain.h5");
  std::vector<std::int64_t> g = read_ints(q, kFt + "raw_grain");
  g[0] = std::int64_t{1} << 62;
  replace_dataset(q, kFt + "raw_grain", H5T_STD_I64LE, H5T_NATIVE_INT64, {g.size()}, g.data());
  EXPECT_REFUSED(granular::io::read_results(q), "raw_grain.h5", "raw_grain[0]", "out of range");
}

TEST_F(ResultsIntegrity, MassTimeBeyondTheTotalMassIsRefused) {
  const std::string p = copy_of(good_, "mass_time.h5");
  std::vector<hsize_t> dims;
  std::vector<double> m = read_doubles(p, kSt + "mass_time", &dims);
  for (double& v : m) v *= 1000;
  replace_dataset(p, kSt + "mass_time", H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, dims, m.data());
  EXPECT_REFUSED(granular::io::read_results(p), "mass_time.h5", "mass_time of window", "total mass");
}

TEST_F(ResultsIntegrity, OptionAttributeDisagreeingWithTheOptionsIsRefused) {
  const std::string p = copy_of(good_, "cells.h5");
  set_string_attr(p, "/estimators/stress", "option.cells", "3,7");
  EXPECT_REFUSED(granular::io::read_results(p), "cells.h5", "option.cells", "disagrees");
}

TEST_F(ResultsIntegrity, FormatVersionNineIsRefused) {
  const std::string p = copy_of(good_, "v9.h5");
  set_u64_attr(p, "/", "format_version_major", 9);
  EXPECT_REFUSED(granular::io::read_results(p), "v9.h5", "format_version_major", "9");
  EXPECT_REFUSED(granular::io::probe_results(p), "v9.h5", "format_version_major");
}

TEST_F(ResultsIntegrity, ReadsFromBytesInMemoryAsFromAPath) {
  std::ifstream in(good_, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const granular::io::ResultsFile f = granular::io::read_results_image(bytes, "memory");
  EXPECT_EQ(f.estimators.size(), 2u);
  EXPECT_REFUSED(granular::io::read_results_image(bytes.substr(0, bytes.size() / 2), "half"), "half");
}

// --- streams: time order and finiteness in every mode ------------------------------------

// Counts pair collisions (any observer would do).
struct CountPairs : Observer {
  std::uint64_t n = 0;
  std::uint32_t wants() const override { return kPairEvents; }
  void on_pair(const PairCollision&) override { ++n; }
};

TEST(StreamIntegrity, EventTimeBeyondTheEndIsRefusedInEveryMode) {
  // An unchecksummed stream (--no-checksum) whose row 5 has a huge but finite
  // time, as a flipped exponent bit makes: every replay mode must refuse it.
  const std::string p = tmp("late.h5");
  {
    Engine e(small_chute());
    RecorderOptions ro;
    ro.checksum = false;
    Recorder rec(p, e, ro);
    e.attach(&rec);
    e.run({.collisions = 2000});
    rec.close();
  }
  for (ReplayMode mode : {ReplayMode::kColumns, ReplayMode::kResimulate}) {
    StreamReader intact(p);
    CountPairs c;
    ReplayOptions o;
    o.mode = mode;
    intact.replay({&c}, o);
    EXPECT_GT(c.n, 0u);
  }
  std::vector<hsize_t> dims;
  std::vector<double> t = read_doubles(p, "/events/time", &dims);
  ASSERT_GT(t.size(), 5u);
  t[5] = 1.4e298;
  {
    File f(p);
    const hid_t d = H5Dopen2(f.id, "/events/time", H5P_DEFAULT);
    ASSERT_GE(H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, t.data()), 0);
    H5Dclose(d);
  }
  for (ReplayMode mode : {ReplayMode::kColumns, ReplayMode::kResimulate}) {
    SCOPED_TRACE(mode == ReplayMode::kColumns ? "columns" : "re-simulation");
    StreamReader r(p);
    CountPairs c;
    ReplayOptions o;
    o.mode = mode;
    EXPECT_REFUSED(r.replay({&c}, o), "late.h5", " 5");
  }
}

}  // namespace
