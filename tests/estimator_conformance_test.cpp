// The conformance suite every registered estimator runs through (the set is
// read from the registry, so a new estimator is covered without editing this
// file):
//   - empty input: no windows, results defined (NaN where undefined), I/O works;
//   - reset: forget everything, then equal to a fresh estimator attached then;
//   - merge of two unequal halves of a run equals one pass over the whole;
//   - merge with an empty estimator changes nothing; mismatches throw;
//   - online equals offline replay: in memory (EventLog) and through the HDF5
//     event stream (Recorder / StreamReader), every bit; two unequal ranges of
//     a stream replayed separately and merged equal the whole replay;
//   - HDF5 results files: state read back bit-identical, results recomputed equal.
// Scenes: a small chute (walls, sieve, escapes, injections), a periodic gas
// (wrapping), a box under gravity (four walls). Estimators that use samples
// (sample_interval() > 0) get them at that interval, from the engine, the
// EventLog and the stream (re-simulated, so the samples are bit-identical).
// Estimators that follow grains from sample to sample (tracks_across_cuts)
// cannot merge two halves of one run in time exactly (a track that straddles
// the cut is lost); for them the halves' merge is checked to add the sums.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "estimator_test_util.hpp"
#include "granular/io/results.hpp"
#include "granular/engine.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/scene.hpp"
#include "granular/stream.hpp"

using namespace granular::io;  // NOLINT(google-build-using-namespace): results files

namespace {

using granular::estimators::test::expect_close_arrays;
using granular::estimators::test::expect_config_error;
using granular::estimators::test::expect_same_arrays;

using namespace granular;
using namespace granular::estimators;

struct SceneCase {
  std::string name;
  Scene scene;
  Options options;
  std::uint64_t transient;  // collisions before measuring
  double t1, t2;            // durations of the two halves
};

Scene small_chute() { return granular::estimators::test::small_chute(3); }

Scene periodic_gas() {
  Scene s;
  s.name = "periodic gas";
  s.domain = DomainKind::kPeriodic;
  s.sieve = false;
  s.gravity = {0.0, 0.0};
  s.width = 40.0;
  s.height = 40.0;
  s.grains = 200;
  s.eps_d = 0.0;
  s.mu = 1.0;
  s.mu_wall = 1.0;
  s.init = InitKind::kRandom;
  s.seed = 5;
  return s;
}

Scene gravity_box() {
  Scene s;
  s.name = "box";
  s.domain = DomainKind::kBox;
  s.sieve = false;
  s.width = 20.0;
  s.height = 40.0;
  s.grains = 120;
  s.mu = 0.95;
  s.mu_wall = 0.95;
  s.collapse_model = CollapseModel::kTC;
  s.init = InitKind::kLattice;
  s.init_spacing = 1.05;
  s.init_temperature = 4.0;
  s.seed = 9;
  return s;
}

// The sample-based estimators' points inside these small scenes (their
// defaults are the paper's heights in the H = 300 chute), sampled often enough
// for a few time units.
Options with_sampled(Options o, const std::string& diffusion_origin, const std::string& correlation_origin) {
  o["diffusion.origin"] = diffusion_origin;
  o["diffusion.sample_interval"] = "0.05";
  o["diffusion.lag_max"] = "1";
  o["correlation.origin"] = correlation_origin;
  o["correlation.sample_interval"] = "0.05";
  return o;
}

// Estimators whose state depends on tracks followed across samples.
bool tracks_across_cuts(const std::string& name) { return name == "diffusion"; }

std::vector<SceneCase> scene_cases() {
  return {
      {"chute", small_chute(),
       with_sampled({{"cells", "5,16"}, {"window", "0.25"}, {"slices", "20,40"}}, "0,50", "0,30"), 20000, 1.3, 2.1},
      {"periodic", periodic_gas(),
       with_sampled({{"cells", "4,5"}, {"window", "0.5"}, {"slices", "10"}}, "0,20", "0,20"), 2000, 2.7, 1.9},
      {"box", gravity_box(), with_sampled({{"cells", "3,4"}, {"window", "0.4"}, {"slices", "5"}}, "0,10", "0,10"), 2000,
       1.1, 2.3},
  };
}

std::vector<std::string> estimator_names() {
  std::vector<std::string> names;
  for (const RegistryEntry& e : registered_estimators()) names.push_back(e.name);
  return names;
}

// max |a - b| <= tol * max(max |a|, tiny) for every element of every array.
// (abs_floor: for quantities that vanish up to rounding, e.g. telescoping sums.)
void expect_arrays_near(const std::vector<NamedArray>& a, const std::vector<NamedArray>& b, double tol,
                        const std::string& what, double abs_floor = 0.0) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (std::size_t i = 0; i < a.size(); ++i) {
    const NamedArray& x = a[i];
    const NamedArray& y = b[i];
    ASSERT_EQ(x.name, y.name) << what;
    ASSERT_EQ(x.shape, y.shape) << what << ": " << x.name;
    ASSERT_EQ(x.integer, y.integer) << what << ": " << x.name;
    if (x.integer) {
      EXPECT_EQ(x.i64, y.i64) << what << ": " << x.name;
      continue;
    }
    double scale = 1e-300, worst = 0.0;
    std::size_t at = 0;
    for (std::size_t k = 0; k < x.f64.size(); ++k) {
      if (std::isfinite(x.f64[k])) scale = std::max(scale, std::abs(x.f64[k]));
    }
    for (std::size_t k = 0; k < x.f64.size(); ++k) {
      const double u = x.f64[k], v = y.f64[k];
      if (std::isnan(u) || std::isnan(v)) {
        EXPECT_EQ(std::isnan(u), std::isnan(v)) << what << ": " << x.name << "[" << k << "]";
        continue;
      }
      const double d = std::abs(u - v);
      if (d > worst) {
        worst = d;
        at = k;
      }
    }
    EXPECT_LE(worst, tol * scale + abs_floor) << what << ": " << x.name << "[" << at << "] " << x.f64[at] << " vs "
                                              << y.f64[at] << " (scale " << scale << ")";
  }
}

void expect_arrays_equal(const std::vector<NamedArray>& a, const std::vector<NamedArray>& b, const std::string& what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].name, b[i].name) << what;
    EXPECT_EQ(a[i].shape, b[i].shape) << what << ": " << a[i].name;
    EXPECT_EQ(a[i].i64, b[i].i64) << what << ": " << a[i].name;
    ASSERT_EQ(a[i].f64.size(), b[i].f64.size()) << what << ": " << a[i].name;
    for (std::size_t k = 0; k < a[i].f64.size(); ++k) {
      const double u = a[i].f64[k], v = b[i].f64[k];
      if (std::isnan(u) && std::isnan(v)) continue;
      ASSERT_EQ(u, v) << what << ": " << a[i].name << "[" << k << "] differs";
    }
  }
}

struct Param {
  std::string estimator;
  std::size_t scene;
};

class Conformance : public ::testing::TestWithParam<Param> {
 protected:
  const SceneCase& sc() const {
    static const std::vector<SceneCase> cases = scene_cases();
    return cases.at(GetParam().scene);
  }
  std::unique_ptr<Estimator> make() const { return make_estimator(GetParam().estimator, sc().scene, sc().options); }
  double sample_interval() const { return make()->sample_interval(); }
  Engine warm_engine() const {
    Engine e(sc().scene);
    e.set_sample_interval(sample_interval());
    e.run({.collisions = sc().transient});
    return e;
  }
  // Stream replays deliver samples (re-simulated: bit-identical to the run's).
  ReplayOptions replay_options(ReplayRange range = {}) const {
    ReplayOptions o;
    o.range = range;
    o.sample_interval = sample_interval();
    if (o.sample_interval > 0.0) o.mode = ReplayMode::kResimulate;
    return o;
  }
  std::string tmp(const std::string& tag) const {
    return (std::filesystem::temp_directory_path() /
            ("granular_conf_" + GetParam().estimator + "_" + sc().name + "_" + tag + ".h5"))
        .string();
  }
};

TEST_P(Conformance, EmptyInput) {
  auto e = make();
  const std::vector<NamedArray> st = e->state();
  EXPECT_EQ(find_array(st, "window_index").size(), 0u);
  const std::vector<NamedArray>& r = e->results();
  EXPECT_FALSE(r.empty());
  EXPECT_EQ(find_array(r, "windows").i64.at(0), 0);
  EXPECT_EQ(e->observed_time(), 0.0);
  const std::string path = tmp("empty");
  write_results(path, {e.get()});
  ResultsFile f = read_results(path);
  ASSERT_EQ(f.estimators.size(), 1u);
  expect_arrays_equal(f.estimators[0]->state(), st, "empty round trip");
  std::filesystem::remove(path);
}

TEST_P(Conformance, MergeOfUnequalHalvesEqualsOnePass) {
  // One pass over [0, t1 + t2] (the run is split in two run() calls, as the
  // command line does in chunks) ...
  Engine e1 = warm_engine();
  auto whole = make();
  e1.attach(whole.get());
  e1.run({.duration = sc().t1});
  e1.run({.duration = sc().t2});
  // ... against the same trajectory (same seed) seen by two estimators.
  Engine e2 = warm_engine();
  auto first = make();
  auto second = make();
  e2.attach(first.get());
  e2.run({.duration = sc().t1});
  e2.detach_all();
  e2.attach(second.get());
  e2.run({.duration = sc().t2});
  EXPECT_EQ(e1.state_hash(), e2.state_hash());
  EXPECT_GT(first->observed_time(), 0.0);
  EXPECT_GT(second->observed_time(), 0.0);
  if (tracks_across_cuts(GetParam().estimator)) {
    // Tracks straddling the cut are lost: merging adds the halves' sums.
    Sums sum = first->snapshot();
    sum.add(second->snapshot());
    first->merge(*second);
    EXPECT_EQ(first->snapshot().total().data, sum.total().data);
    EXPECT_NEAR(first->observed_time(), sc().t1 + sc().t2, 1e-9);
    return;
  }
  first->merge(*second);
  expect_arrays_near(first->state(), whole->state(), 1e-12, "merged halves vs one pass: state");
  // Results: the same up to rounding amplified by the derived quantities.
  expect_arrays_near(first->values(), whole->values(), 1e-9, "merged halves vs one pass: values", 1e-12);
  EXPECT_NEAR(first->observed_time(), sc().t1 + sc().t2, 1e-9);
}

TEST_P(Conformance, MergeWithEmptyChangesNothing) {
  Engine e = warm_engine();
  auto a = make();
  e.attach(a.get());
  e.run({.duration = sc().t1});
  const std::vector<NamedArray> before = a->state();
  auto empty = make();
  a->merge(*empty);
  expect_arrays_equal(a->state(), before, "merge with empty");
}

TEST_P(Conformance, MergeMismatchThrows) {
  auto a = make();
  Options other = sc().options;
  other["cells"] = "2,3";
  auto b = make_estimator(GetParam().estimator, sc().scene, other);
  EXPECT_THROW(a->merge(*b), MergeError);
  Options w = sc().options;
  w["window"] = "0.125";
  auto c = make_estimator(GetParam().estimator, sc().scene, w);
  EXPECT_THROW(a->merge(*c), MergeError);
  Scene s2 = sc().scene;
  s2.mu = 0.5;
  auto d = make_estimator(GetParam().estimator, s2, sc().options);
  EXPECT_THROW(a->merge(*d), MergeError);
  Scene s3 = sc().scene;
  s3.seed += 17;  // a replica: merges
  auto r = make_estimator(GetParam().estimator, s3, sc().options);
  EXPECT_NO_THROW(a->merge(*r));
  for (const RegistryEntry& other_name : registered_estimators()) {
    if (other_name.name == GetParam().estimator) continue;
    auto o = make_estimator(other_name.name, sc().scene, sc().options);
    EXPECT_THROW(a->merge(*o), MergeError);
  }
}

TEST_P(Conformance, ResetForgetsAndKeepsObserving) {
  Engine e1 = warm_engine();
  auto a = make();
  e1.attach(a.get());
  e1.run({.duration = sc().t1});
  a->reset();
  EXPECT_EQ(find_array(a->state(), "window_index").size(), 0u);
  e1.run({.duration = sc().t2});
  Engine e2 = warm_engine();
  e2.run({.duration = sc().t1});
  auto b = make();
  e2.attach(b.get());
  e2.run({.duration = sc().t2});
  expect_arrays_near(a->state(), b->state(), 1e-12, "reset then observe vs fresh");
}

TEST_P(Conformance, OnlineEqualsOfflineReplay) {
  Engine e = warm_engine();
  auto online = make();
  EventLog log;
  e.attach(&log);
  e.attach(online.get());
  e.run({.duration = sc().t1});
  e.run({.duration = sc().t2});
  auto offline = make();
  log.replay(*offline);
  expect_arrays_equal(online->state(), offline->state(), "online vs replay");
  expect_arrays_equal(online->results(), offline->results(), "online vs replay: results");
  // The same estimator inside an EstimatorSet (shared kinematics with every
  // other registered estimator) gives the same bits.
  EstimatorSet set;
  for (const std::string& name : estimator_names()) set.add(make_estimator(name, sc().scene, sc().options));
  log.replay(set);
  expect_arrays_equal(online->state(), set.find(GetParam().estimator)->state(), "alone vs in a set");
}

TEST_P(Conformance, OnlineEqualsStreamReplay) {
  Engine e = warm_engine();
  const std::string path = tmp("stream");
  auto online = make();
  {
    Recorder rec(path, e, {.profile = StreamProfile::kFull});
    e.attach(&rec);
    e.attach(online.get());
    e.run({.duration = sc().t1});
    e.run({.duration = sc().t2});
    rec.close();
  }
  StreamReader stream(path);
  auto offline = make();
  const ReplayResult r = stream.replay({offline.get()}, replay_options());
  EXPECT_GT(r.events(), 100u);
  expect_arrays_equal(online->state(), offline->state(), "online vs stream replay");
  // Two unequal time ranges of the stream, replayed separately (the second
  // starts from the state the reader reconstructs there), merged. (Ranges by
  // event number do not tile time: [0, k) ends at event k-1's time and [k, n)
  // starts at event k's.)
  const double split = r.time_start + (r.time_end - r.time_start) / 3.0;
  auto first = make();
  auto second = make();
  stream.replay({first.get()}, replay_options({.to_time = split}));
  stream.replay({second.get()}, replay_options({.from_time = split}));
  first->merge(*second);
  if (!tracks_across_cuts(GetParam().estimator)) {
    expect_arrays_near(first->state(), offline->state(), 1e-12, "merged stream ranges vs whole stream");
  }
  std::filesystem::remove(path);
}

TEST_P(Conformance, ResultsFileRoundTrip) {
  Engine e = warm_engine();
  auto a = make();
  e.attach(a.get());
  e.run({.duration = sc().t1 + sc().t2});
  const std::string path = tmp("roundtrip");
  write_results(path, {a.get()}, {{"command", "test"}});
  ResultsFile f = read_results(path);
  EXPECT_EQ(f.run.at("command"), "test");
  EXPECT_EQ(scene_key(f.scene), scene_key(sc().scene));
  ASSERT_EQ(f.estimators.size(), 1u);
  expect_arrays_equal(f.estimators[0]->state(), a->state(), "file state");
  expect_arrays_equal(f.estimators[0]->results(), a->results(), "recomputed results");
  expect_arrays_equal(read_arrays(path, "/estimators/" + GetParam().estimator + "/results"), a->results(),
                      "stored results");
  std::filesystem::remove(path);
}

TEST_P(Conformance, ResultsHaveErrorBars) {
  Engine e = warm_engine();
  auto a = make();
  e.attach(a.get());
  e.run({.duration = sc().t1 + sc().t2});
  const std::vector<NamedArray>& r = a->results();
  int statistical = 0;
  for (const NamedArray& x : r) {
    const NamedArray* err = find_array_or_null(r, x.name + "_err");
    if (!err) continue;
    ++statistical;
    ASSERT_EQ(err->shape, x.shape) << x.name;
    EXPECT_NE(find_array_or_null(r, x.name + "_tau"), nullptr) << x.name;
    EXPECT_NE(find_array_or_null(r, x.name + "_converged"), nullptr) << x.name;
    // Errors are >= 0, or NaN where the value is undefined or rests on a
    // single window (no leave-one-out estimate exists then).
    bool any_value = false, any_error = false;
    for (std::size_t k = 0; k < x.f64.size(); ++k) {
      EXPECT_TRUE(std::isnan(err->f64[k]) || err->f64[k] >= 0.0) << x.name << "[" << k << "]";
      if (std::isfinite(x.f64[k])) any_value = true;
      if (std::isfinite(err->f64[k])) any_error = true;
      if (std::isnan(x.f64[k])) {
        EXPECT_TRUE(std::isnan(err->f64[k])) << x.name << "[" << k << "]";
      }
    }
    if (any_value) {
      EXPECT_TRUE(any_error) << x.name;
    }
  }
  EXPECT_GT(statistical, 0);
}

std::vector<Param> params() {
  std::vector<Param> p;
  for (const std::string& n : estimator_names()) {
    for (std::size_t s = 0; s < scene_cases().size(); ++s) p.push_back({n, s});
  }
  return p;
}

INSTANTIATE_TEST_SUITE_P(Registry, Conformance, ::testing::ValuesIn(params()), [](const auto& info) {
  std::string id = info.param.estimator;  // registry names may hold '-' (free-times); test names may not
  std::replace(id.begin(), id.end(), '-', '_');
  return id + "_" + scene_cases()[info.param.scene].name;
});

TEST(Registry, TheFourFieldEstimatorsAreRegistered) {
  const std::vector<std::string> names = estimator_names();
  for (const char* n : {"profiles", "fabric", "stress", "energy"}) {
    EXPECT_NE(std::find(names.begin(), names.end(), n), names.end()) << n;
  }
  for (const RegistryEntry& e : registered_estimators()) EXPECT_FALSE(e.description.empty()) << e.name;
}

// Every key an estimator accepts (the list its refusal of an unknown key
// gives) is in its options(), and those options rebuild an estimator with the
// same options(): no key is lost when results files store options or merges
// compare them.
TEST(Registry, OptionsHoldEveryAcceptedKeyAndRebuildTheSame) {
  const Scene s;  // the paper's chute (W = 50, H = 300): every estimator's defaults fit it
  for (const RegistryEntry& e : registered_estimators()) {
    std::string known;
    try {
      make_estimator(e.name, s, {{"no_such_key", "1"}});
      ADD_FAILURE() << e.name << ": an unknown key was accepted";
      continue;
    } catch (const ConfigError& err) {
      const std::string what = err.what();
      const auto at = what.find("(known: ");
      ASSERT_NE(at, std::string::npos) << what;
      known = what.substr(at + 8, what.rfind(')') - at - 8);
    }
    const Options written = make_estimator(e.name, s)->options();
    std::size_t keys = 0;
    for (std::size_t a = 0; a < known.size();) {
      const std::size_t b = std::min(known.find(", ", a), known.size());
      const std::string key = known.substr(a, b - a);
      EXPECT_EQ(written.count(key), 1u) << e.name << ": accepts " << key << " but options() lacks it";
      ++keys;
      a = b + 2;
    }
    EXPECT_GE(keys, 6u) << e.name << ": the common keys at least";  // region, cells, window, t0, slices, slice_width
    EXPECT_EQ(make_estimator(e.name, s, written)->options(), written) << e.name;
  }
}

TEST(Registry, UnknownNamesAndBadOptionsAreRefusedWithTheKey) {
  const Scene s = small_chute();
  try {
    make_estimator("nosuch", s);
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("known: "), std::string::npos) << e.what();
  }
  const auto expect_message = [&](const Options& o, const std::string& text) {
    expect_config_error("profiles", s, o, text);
  };
  expect_message({{"window", "-1"}}, "profiles: window = -1: must be > 0");
  expect_message({{"cells", "0,3"}}, "profiles: cells = 0,3: counts must be integers >= 1");
  expect_message({{"region", "1,0,0,1"}}, "profiles: region = 1,0,0,1: must have x0 < x1");
  expect_message({{"slices", "500"}}, "profiles: slices = 500: every height must lie in the region");
  expect_message({{"bogus", "1"}}, "profiles: bogus = 1: unknown option");
  expect_message({{"profiles.window", "abc"}}, "profiles: window = abc: must be a number");
  EXPECT_NO_THROW(make_estimator("profiles", s, {{"stress.anything", "1"}}));  // another estimator's key
  EXPECT_THROW(parse_estimator_list("profiles,nosuch"), ConfigError);
  EXPECT_THROW(parse_estimator_list("profiles,profiles"), ConfigError);
  EXPECT_EQ(parse_estimator_list("profiles, fabric").size(), 2u);
}

}  // namespace
