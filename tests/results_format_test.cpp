// Files that describe themselves (docs/format.md, "Results files" and
// "Encodings"): numbers stored as numbers, arrays' axes and components
// named, one string type, the /h5md group, results files written before
// these (format 1.1, tests/data/results-1.1.h5) still read by every reader,
// and every command given the wrong kind of file saying what the file is.
//
// Expected values are written out by hand from the documented encoding, never
// taken from the code under test.
#include <gtest/gtest.h>
#include <hdf5.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "cli_test_util.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/io.hpp"
#include "granular/scene.hpp"
#include "granular/version.hpp"

namespace {

using namespace granular;
using granular::test::CliTest;
using granular::test::kTool;
using granular::test::Result;
namespace fs = std::filesystem;

const std::string kScene = std::string(GRANULAR_SOURCE_DIR) + "/data/scenes/periodic-elastic.toml";
// Written by `granular run data/scenes/periodic-elastic.toml -n 4000 --transient 1000
// --estimators energy --set cells=1,2 --set window=5` of commit 3aaf161 (results
// format 1.1: every /run attribute and option a string).
const std::string kOldResults = std::string(GRANULAR_SOURCE_DIR) + "/tests/data/results-1.1.h5";
// Written by `granular run data/scenes/periodic-elastic.toml -n 4000 --transient 1000
// --estimators energy,free-times --set cells=1,2 --set window=5 --set free-times.raw_cap=50
// --set free-times.bins_per_decade=5` of commit 45d6373 (results format 2.0, where an
// option's type followed its text: window, t0, slice_width and region stored as int64).
const std::string kResults20 = std::string(GRANULAR_SOURCE_DIR) + "/tests/data/results-2.0.h5";

std::string q(const std::string& s) { return "'" + s + "'"; }

// The stored type of an attribute of `object` in `file`.
struct AttrType {
  H5T_class_t cls = H5T_NO_CLASS;
  bool is_signed = false;
  bool variable = false;  // strings: variable-length
  bool utf8 = false;      // strings: UTF-8
  std::size_t bytes = 0;
  hssize_t points = -1;
  int rank = -1;
};

AttrType attr_type(const std::string& file, const std::string& object, const std::string& name) {
  AttrType out;
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f < 0) return out;
  const hid_t o = H5Oopen(f, object.c_str(), H5P_DEFAULT);
  if (o >= 0 && H5Aexists(o, name.c_str()) > 0) {
    const hid_t a = H5Aopen(o, name.c_str(), H5P_DEFAULT);
    const hid_t t = H5Aget_type(a), sp = H5Aget_space(a);
    out.cls = H5Tget_class(t);
    out.bytes = H5Tget_size(t);
    if (out.cls == H5T_INTEGER) out.is_signed = H5Tget_sign(t) == H5T_SGN_2;
    if (out.cls == H5T_STRING) {
      out.variable = H5Tis_variable_str(t) > 0;
      out.utf8 = H5Tget_cset(t) == H5T_CSET_UTF8;
    }
    out.points = H5Sget_simple_extent_npoints(sp);
    out.rank = H5Sget_simple_extent_ndims(sp);
    H5Sclose(sp), H5Tclose(t), H5Aclose(a);
  }
  if (o >= 0) H5Oclose(o);
  H5Fclose(f);
  return out;
}

// Every string attribute of every object in the file that is not
// variable-length UTF-8, as "OBJECT@NAME".
std::vector<std::string> strings_not_vlen_utf8(const std::string& file) {
  struct Walk {
    std::vector<std::string> bad;
    std::string object;
  } walk;
  const hid_t f = H5Fopen(file.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, H5P_DEFAULT);
  if (f < 0) return {"cannot open " + file};
  H5Ovisit(
      f, H5_INDEX_NAME, H5_ITER_INC,
      [](hid_t root, const char* name, const H5O_info_t*, void* op) -> herr_t {
        auto* w = static_cast<Walk*>(op);
        const hid_t o = H5Oopen(root, name, H5P_DEFAULT);
        w->object = name;
        H5Aiterate2(
            o, H5_INDEX_NAME, H5_ITER_INC, nullptr,
            [](hid_t loc, const char* attr, const H5A_info_t*, void* op2) -> herr_t {
              auto* w2 = static_cast<Walk*>(op2);
              const hid_t a = H5Aopen(loc, attr, H5P_DEFAULT);
              const hid_t t = H5Aget_type(a);
              if (H5Tget_class(t) == H5T_STRING && (H5Tis_variable_str(t) <= 0 || H5Tget_cset(t) != H5T_CSET_UTF8)) {
                w2->bad.push_back(w2->object + "@" + attr);
              }
              H5Tclose(t), H5Aclose(a);
              return 0;
            },
            w);
        H5Oclose(o);
        return 0;
      },
      &walk);
  H5Fclose(f);
  return walk.bad;
}

class ResultsFormat : public CliTest {
 protected:
  ResultsFormat() : CliTest("results-format") {}
  Result granular(const std::string& args) const { return sh(q(kTool) + " " + args); }
  // A short run writing a results file, a stream and a checkpoint.
  void make_files() {
    const Result r = granular("run " + q(kScene) +
                              " -n 3000 --transient 500 --quiet --estimators energy,stress"
                              " --set cells=1,2 --set window=5 --set slices=20 --out " +
                              q(path("results.h5")) + " --record " + q(path("stream.h5")) + " --checkpoint " +
                              q(path("checkpoint.h5")));
    ASSERT_EQ(r.rc, 0) << r.err;
  }
};

std::size_t lines(const std::string& s) {
  std::size_t n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

// --- numbers stored as numbers ------------------------------------------------------

TEST_F(ResultsFormat, RunAttributesAreStoredWithTheirType) {
  const Scene scene = load_scene(kScene);
  const auto e = estimators::make_estimator("energy", scene, {{"cells", "1,2"}});
  const std::string p = path("typed.h5");
  // Each attribute as written and as read back as text: integers, booleans
  // and strings exactly; floats in the shortest form of the same double.
  struct Attr {
    const char* key;
    const char* written;
    const char* read;
  };
  const Attr attrs[] = {{"collisions", "10000000", "10000000"},
                        {"seed", "18446744073709551615", "18446744073709551615"},
                        {"negative", "-3", "-3"},
                        {"ratio", "0.25", "0.25"},
                        {"exponent", "1e-3", "0.001"},
                        {"flag", "true", "true"},
                        {"off", "false", "false"},
                        {"cells", "25,150", "25,150"},
                        {"region", "-25,25,0.5,300", "-25,25,0.5,300"},
                        {"label", "007", "007"},
                        {"tool", "granular run", "granular run"},
                        {"empty", "", ""},
                        {"not_a_list", "1,,2", "1,,2"},
                        {"infinite", "inf", "inf"}};
  std::map<std::string, std::string> run, want;
  for (const Attr& a : attrs) {
    run[a.key] = a.written;
    want[a.key] = a.read;
  }
  io::write_results(p, {e.get()}, run);

  EXPECT_EQ(attr_type(p, "/run", "collisions").cls, H5T_INTEGER);
  EXPECT_TRUE(attr_type(p, "/run", "collisions").is_signed);
  EXPECT_EQ(attr_type(p, "/run", "seed").cls, H5T_INTEGER);  // above int64: unsigned
  EXPECT_FALSE(attr_type(p, "/run", "seed").is_signed);
  EXPECT_EQ(attr_type(p, "/run", "negative").cls, H5T_INTEGER);
  EXPECT_EQ(attr_type(p, "/run", "ratio").cls, H5T_FLOAT);
  EXPECT_EQ(attr_type(p, "/run", "exponent").cls, H5T_FLOAT);
  EXPECT_EQ(attr_type(p, "/run", "flag").cls, H5T_ENUM);  // h5py's boolean
  EXPECT_EQ(attr_type(p, "/run", "flag").bytes, 1u);
  const AttrType cells = attr_type(p, "/run", "cells");
  EXPECT_EQ(cells.cls, H5T_INTEGER);
  EXPECT_EQ(cells.rank, 1);
  EXPECT_EQ(cells.points, 2);
  const AttrType region = attr_type(p, "/run", "region");
  EXPECT_EQ(region.cls, H5T_FLOAT);
  EXPECT_EQ(region.points, 4);
  for (const char* s : {"label", "tool", "empty", "not_a_list", "infinite"}) {
    const AttrType t = attr_type(p, "/run", s);
    EXPECT_EQ(t.cls, H5T_STRING) << s;
    EXPECT_TRUE(t.variable && t.utf8) << s;
  }

  // Read back as text (the table above).
  const io::ResultsFile f = io::read_results(p);
  EXPECT_EQ(f.run, want);
}

TEST_F(ResultsFormat, OptionsAreTypedAndRebuildTheEstimator) {
  const Scene scene = load_scene(kScene);
  const auto e =
      estimators::make_estimator("free-times", scene, {{"cells", "1,2"}, {"window", "2.5"}, {"raw_cap", "100"}});
  const std::string p = path("options.h5");
  io::write_results(p, {e.get()});
  const std::string g = "/estimators/free-times";
  EXPECT_EQ(attr_type(p, g, "option.cells").cls, H5T_INTEGER);
  EXPECT_EQ(attr_type(p, g, "option.cells").points, 2);
  EXPECT_EQ(attr_type(p, g, "option.window").cls, H5T_FLOAT);
  EXPECT_EQ(attr_type(p, g, "option.raw_cap").cls, H5T_INTEGER);
  EXPECT_EQ(attr_type(p, g, "option.attribute").cls, H5T_STRING);  // "start": a word
  const io::ResultsFile f = io::read_results(p);
  ASSERT_EQ(f.estimators.size(), 1u);
  EXPECT_EQ(f.estimators[0]->options(), e->options());
  EXPECT_EQ(f.estimators[0]->options().at("cells"), "1,2");
}

// Each option is stored with its key's declared type, whatever its text looks
// like: a float written as a whole number (window=5, t0=0, region -20,20,0,40)
// is a double, an empty list the empty string.
TEST_F(ResultsFormat, OptionsAreStoredWithTheirDeclaredType) {
  const Scene scene = load_scene(kScene);
  const auto e = estimators::make_estimator("free-times", scene, {{"window", "5"}, {"bins_per_decade", "5"}});
  const std::string p = path("declared.h5");
  io::write_results(p, {e.get()});
  const std::string g = "/estimators/free-times";
  EXPECT_EQ(attr_type(p, g, "option.window").cls, H5T_FLOAT);
  EXPECT_EQ(attr_type(p, g, "option.t0").cls, H5T_FLOAT);
  EXPECT_EQ(attr_type(p, g, "option.slice_width").cls, H5T_FLOAT);
  EXPECT_EQ(attr_type(p, g, "option.region").cls, H5T_FLOAT);
  EXPECT_EQ(attr_type(p, g, "option.region").points, 4);
  EXPECT_EQ(attr_type(p, g, "option.cells").cls, H5T_INTEGER);
  EXPECT_EQ(attr_type(p, g, "option.bins_per_decade").cls, H5T_INTEGER);
  EXPECT_EQ(attr_type(p, g, "option.slices").cls, H5T_STRING);  // no slices: the empty string
  const io::ResultsFile f = io::read_results(p);
  ASSERT_EQ(f.estimators.size(), 1u);
  EXPECT_EQ(f.estimators[0]->options(), e->options());
  EXPECT_EQ(f.estimators[0]->options().at("window"), "5");
}

// Files of format 2.0 written before the options had declared types (a
// whole-number float stored as int64) still read, rebuild the same
// estimators, and merge with files written now.
TEST_F(ResultsFormat, FilesWithFloatOptionsStoredAsIntegersStillRead) {
  ASSERT_EQ(attr_type(kResults20, "/estimators/energy", "option.window").cls, H5T_INTEGER);  // the old encoding
  ASSERT_EQ(attr_type(kResults20, "/estimators/energy", "option.region").cls, H5T_INTEGER);
  const io::ResultsFile f = io::read_results(kResults20);
  ASSERT_EQ(f.estimators.size(), 2u);
  EXPECT_EQ(f.estimators[0]->name(), "energy");
  EXPECT_EQ(f.estimators[0]->options().at("window"), "5");
  EXPECT_EQ(f.estimators[0]->config().window, 5.0);
  EXPECT_EQ(f.estimators[0]->options().at("region"), "-20,20,0,40");
  EXPECT_EQ(f.estimators[1]->name(), "free-times");
  EXPECT_EQ(f.estimators[1]->options().at("bins_per_decade"), "5");
  EXPECT_EQ(f.estimators[1]->options().at("raw_cap"), "50");
  // The same run now: equal options, so the two merge.
  const Result r = granular("run " + q(kScene) +
                            " -n 4000 --transient 1000 --quiet --estimators energy,free-times --set cells=1,2"
                            " --set window=5 --set free-times.raw_cap=50 --set free-times.bins_per_decade=5 --out " +
                            q(path("new.h5")));
  ASSERT_EQ(r.rc, 0) << r.err;
  EXPECT_EQ(attr_type(path("new.h5"), "/estimators/energy", "option.window").cls, H5T_FLOAT);
  const Result m = granular("merge " + q(kResults20) + " " + q(path("new.h5")) + " --out " + q(path("merged.h5")));
  ASSERT_EQ(m.rc, 0) << m.err;
  EXPECT_EQ(io::read_results(path("merged.h5")).estimators.at(0)->options(), f.estimators[0]->options());
}

// --- axes and components -----------------------------------------------------------

TEST_F(ResultsFormat, ArraysNameTheirAxesAndComponents) {
  make_files();
  const std::string p = path("results.h5");
  const std::vector<estimators::NamedArray> r = io::read_arrays(p, "/estimators/stress/results");
  const auto& sigma = estimators::find_array(r, "sigma");
  EXPECT_EQ(sigma.dims, (std::vector<std::string>{"y", "x", "component"}));
  EXPECT_EQ(sigma.components, (std::vector<std::string>{"xx", "xy", "yy"}));
  const auto& err = estimators::find_array(r, "sigma_err");
  EXPECT_EQ(err.dims, sigma.dims);
  EXPECT_EQ(err.components, sigma.components);
  EXPECT_EQ(estimators::find_array(r, "sigma_converged").components, sigma.components);
  const auto& slice = estimators::find_array(r, "slice_sigma");
  EXPECT_EQ(slice.dims, (std::vector<std::string>{"slice", "x", "component"}));
  const auto& velocity = estimators::find_array(r, "velocity");
  EXPECT_EQ(velocity.components, (std::vector<std::string>{"x", "y"}));
  EXPECT_EQ(estimators::find_array(r, "density").dims, (std::vector<std::string>{"y", "x"}));
  EXPECT_EQ(estimators::find_array(r, "x").dims, (std::vector<std::string>{"x"}));
  EXPECT_EQ(estimators::find_array(r, "slice_y").dims, (std::vector<std::string>{"slice"}));
  EXPECT_EQ(estimators::find_array(r, "sigma").unit, "mass/time^2");
  // The raw sums: the window axis first.
  const std::vector<estimators::NamedArray> s = io::read_arrays(p, "/estimators/stress/state");
  EXPECT_EQ(estimators::find_array(s, "window_index").dims, (std::vector<std::string>{"window"}));
  for (const auto& a : s) {
    if (a.shape.size() >= 3) {
      ASSERT_FALSE(a.dims.empty()) << a.name;
      EXPECT_EQ(a.dims.front(), "window") << a.name;
    }
  }
  // Stored as string lists that any HDF5 reader sees.
  const AttrType t = attr_type(p, "/estimators/stress/results/sigma", "components");
  EXPECT_EQ(t.cls, H5T_STRING);
  EXPECT_EQ(t.points, 3);
}

// --- one string type, /h5md --------------------------------------------------------

TEST_F(ResultsFormat, EveryStringIsVariableLengthUtf8) {
  make_files();
  for (const char* file : {"results.h5", "stream.h5", "checkpoint.h5"}) {
    EXPECT_EQ(strings_not_vlen_utf8(path(file)), std::vector<std::string>{}) << file;
  }
  // The files written before (fixed-length strings) still read.
  const std::string legacy = std::string(GRANULAR_SOURCE_DIR) + "/tests/data/legacy-cells-stream-1.1.h5";
  ASSERT_FALSE(strings_not_vlen_utf8(legacy).empty());
  EXPECT_EQ(StreamReader(legacy).info().creator.rfind("granular ", 0), 0u);
}

TEST_F(ResultsFormat, ResultsFilesCarryAnH5mdGroup) {
  make_files();
  // H5MD 1.1's required part: h5md/version (two integers), author/name,
  // creator/name and creator/version; the stream adds its module.
  for (const char* file : {"results.h5", "stream.h5"}) {
    const std::string p = path(file);
    const AttrType v = attr_type(p, "/h5md", "version");
    EXPECT_EQ(v.cls, H5T_INTEGER) << file;
    EXPECT_EQ(v.points, 2) << file;
    EXPECT_EQ(attr_type(p, "/h5md/creator", "name").cls, H5T_STRING) << file;
    EXPECT_EQ(attr_type(p, "/h5md/creator", "version").cls, H5T_STRING) << file;
    EXPECT_EQ(attr_type(p, "/h5md/author", "name").cls, H5T_STRING) << file;
  }
  EXPECT_EQ(attr_type(path("stream.h5"), "/h5md/modules/granular_events", "version").points, 2);
  EXPECT_EQ(attr_type(path("results.h5"), "/h5md/modules/granular_events", "version").points, -1);  // none
  // The same group as the stream's, whose reader checks it: creator "granular".
  EXPECT_EQ(StreamReader(path("stream.h5")).info().creator, std::string("granular ") + kVersion);
}

// --- files of format 1.1 -----------------------------------------------------------

TEST_F(ResultsFormat, OldStringValuedFilesStillRead) {
  ASSERT_EQ(attr_type(kOldResults, "/run", "collisions").cls, H5T_STRING);  // the old encoding
  const io::ResultsFile f = io::read_results(kOldResults);
  EXPECT_EQ(f.run.at("collisions"), "4000");
  EXPECT_EQ(f.run.at("transient_collisions"), "1000");
  EXPECT_EQ(f.run.at("simulated_time"), "18.980455511858089");  // kept as it was written
  ASSERT_EQ(f.estimators.size(), 1u);
  EXPECT_EQ(f.estimators[0]->name(), "energy");
  EXPECT_EQ(f.estimators[0]->options().at("cells"), "1,2");
  // No dims in the old file: read as empty.
  EXPECT_TRUE(
      estimators::find_array(io::read_arrays(kOldResults, "/estimators/energy/results"), "temperature").dims.empty());
}

TEST_F(ResultsFormat, CommandsReadOldFiles) {
  // merge an old file with a new one of the same scene and options, then plan
  // on the old file.
  Result r = granular("run " + q(kScene) +
                      " -n 4000 --transient 1000 --seed 2 --quiet --estimators energy"
                      " --set cells=1,2 --set window=5 --out " +
                      q(path("new.h5")));
  ASSERT_EQ(r.rc, 0) << r.err;
  r = granular("merge " + q(kOldResults) + " " + q(path("new.h5")) + " --out " + q(path("merged.h5")));
  ASSERT_EQ(r.rc, 0) << r.err;
  const io::ResultsFile m = io::read_results(path("merged.h5"));
  EXPECT_EQ(m.run.at("collisions"), "8000");  // 4000 + 4000, now an integer
  EXPECT_EQ(attr_type(path("merged.h5"), "/run", "collisions").cls, H5T_INTEGER);
  r = granular("plan " + q(kOldResults) + " --all");
  EXPECT_EQ(r.rc, 0) << r.err;
}

TEST_F(ResultsFormat, ReportReadsOldFiles) {
  // report.py reads the typed attributes and the strings of format 1.1 alike.
  const Result r = sh("/usr/bin/python3 " + q(std::string(GRANULAR_SOURCE_DIR) + "/tools/report/report.py") +
                      " --results " + q(kOldResults) + " --out " + q(path("report")) + " --quick");
  EXPECT_EQ(r.rc, 0) << r.err;
  EXPECT_TRUE(fs::exists(path("report/index.html")));
}

TEST_F(ResultsFormat, FitReadsAFileWrittenInTheOldEncoding) {
  // The stored 1.1 file has no slices for the fit; a new file with slices,
  // rewritten in the 1.1 encoding (tests/downgrade_results.py), has.
  Result r = granular("run " + q(kScene) +
                      " -n 4000 --transient 1000 --quiet --estimators energy,free-times"
                      " --set cells=1,2 --set window=5 --set slices=20 --out " +
                      q(path("old.h5")));
  ASSERT_EQ(r.rc, 0) << r.err;
  r = sh("/usr/bin/python3 " + q(std::string(GRANULAR_SOURCE_DIR) + "/tests/downgrade_results.py") + " " +
         q(path("old.h5")));
  ASSERT_EQ(r.rc, 0) << r.err;
  ASSERT_EQ(attr_type(path("old.h5"), "/run", "collisions").cls, H5T_STRING);
  ASSERT_EQ(attr_type(path("old.h5"), "/estimators/energy", "option.cells").cls, H5T_STRING);
  r = granular("fit " + q(path("old.h5")) + " --json " + q(path("fit.json")));
  EXPECT_EQ(r.rc, 0) << r.err;
  EXPECT_TRUE(fs::exists(path("fit.json")));
  const io::ResultsFile f = io::read_results(path("old.h5"));
  EXPECT_EQ(f.run.at("collisions"), "4000");
  EXPECT_EQ(f.estimators.size(), 2u);
}

// --- the kinds of file -------------------------------------------------------------

TEST_F(ResultsFormat, FileKindTellsEachKind) {
  make_files();
  EXPECT_EQ(io::file_kind(path("results.h5")), io::FileKind::kResults);
  EXPECT_EQ(io::file_kind(path("stream.h5")), io::FileKind::kStream);
  EXPECT_EQ(io::file_kind(path("checkpoint.h5")), io::FileKind::kCheckpoint);
  EXPECT_EQ(io::file_kind(kOldResults), io::FileKind::kResults);
  EXPECT_EQ(io::file_kind(path("missing.h5")), io::FileKind::kMissing);
  { std::ofstream(path("text.h5")) << "not hdf5\n"; }
  EXPECT_EQ(io::file_kind(path("text.h5")), io::FileKind::kNotHdf5);
  {
    const hid_t f = H5Fcreate(path("other.h5").c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    H5Fclose(f);
  }
  EXPECT_EQ(io::file_kind(path("other.h5")), io::FileKind::kOther);
  EXPECT_NO_THROW(io::require_kind(path("results.h5"), io::FileKind::kResults));
  EXPECT_THROW(io::require_kind(path("stream.h5"), io::FileKind::kResults), io::FileKindError);
}

TEST_F(ResultsFormat, EveryCommandNamesTheKindItWasGiven) {
  make_files();
  const std::string res = q(path("results.h5")), str = q(path("stream.h5")), cp = q(path("checkpoint.h5"));
  const std::string out = " --out " + q(path("out.h5"));
  struct Case {
    std::string args, says;
  };
  const std::vector<Case> cases = {
      {"fit " + str, "stream.h5: this is an event stream, not a results file: run `granular estimate"},
      {"fit " + cp, "checkpoint.h5: this is a checkpoint, not a results file: run `granular run --resume"},
      {"report " + str + " --out " + q(path("rep")), "stream.h5: this is an event stream, not a results file"},
      {"merge " + res + " " + cp + out, "checkpoint.h5: this is a checkpoint, not a results file"},
      {"merge " + res + " " + str + out, "stream.h5: this is an event stream, not a results file"},
      {"plan " + str + " --all", "stream.h5: this is an event stream, not a results file"},
      {"estimate " + res + " --estimators energy" + out, "results.h5: this is a results file, not an event stream"},
      {"estimate " + cp + " --estimators energy" + out, "checkpoint.h5: this is a checkpoint, not an event stream"},
      {"replay " + res, "results.h5: this is a results file, not an event stream"},
      {"info " + cp, "checkpoint.h5: this is a checkpoint, not an event stream"},
      {"run --resume " + str + " -n 10 --quiet", "stream.h5: this is an event stream, not a checkpoint"},
      {"run --resume " + res + " -n 10 --quiet", "results.h5: this is a results file, not a checkpoint"},
      {"run " + str + " -n 10 --quiet", "stream.h5: this is an event stream, not a scene file (TOML)"},
      {"run " + cp + " -n 10 --quiet",
       "checkpoint.h5: this is a checkpoint, not a scene file (TOML): `granular run --resume"},
      {"ensemble " + res + " --replicas 2 --estimators energy --out " + q(path("ens")),
       "results.h5: this is a results file, not a scene file"},
  };
  for (const Case& c : cases) {
    const Result r = granular(c.args);
    EXPECT_NE(r.rc, 0) << c.args;
    EXPECT_EQ(lines(r.err), 1u) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find(c.says), std::string::npos) << c.args << "\n" << r.err;
  }
}

}  // namespace
