// Scene parsing and validation: every shipped scene parses, every constraint
// is refused with a one-line "FILE: KEY = VALUE: CONSTRAINT" message.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "granular/scene.hpp"

namespace fs = std::filesystem;
using granular::CollapseModel;
using granular::DomainKind;
using granular::InitKind;
using granular::Scene;
using granular::SceneError;

namespace {

const std::string kScenes = std::string(GRANULAR_SOURCE_DIR) + "/data/scenes";

// The message parse_scene(text, "scene.toml") throws, or "<no error>".
std::string parse_error(const std::string& text) {
  try {
    granular::parse_scene(text, "scene.toml");
  } catch (const SceneError& e) {
    return e.what();
  }
  return "<no error>";
}

std::string validate_error(const Scene& s) {
  try {
    granular::validate(s);
  } catch (const SceneError& e) {
    return e.what();
  }
  return "<no error>";
}

std::string load_error(const std::string& path) {
  try {
    granular::load_scene(path);
  } catch (const SceneError& e) {
    return e.what();
  }
  return "<no error>";
}

std::string state_error(const Scene& s) {
  try {
    granular::load_initial_state(s);
  } catch (const SceneError& e) {
    return e.what();
  }
  return "<no error>";
}

void write(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream out(p, std::ios::binary);
  out << text;
  ASSERT_TRUE(out.good()) << p;
}

fs::path temp_dir(const std::string& name) {
  fs::path d = fs::path(::testing::TempDir()) / ("granular_scene_test_" + name);
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

bool one_line(const std::string& s) { return s.find('\n') == std::string::npos; }

}  // namespace

// --- shipped scenes -----------------------------------------------------------

TEST(SceneDefaults, DefaultSceneParsesWithExpectedValues) {
  const std::string path = kScenes + "/chute-w50-mu0.9-p0.5.toml";
  const Scene s = granular::load_scene(path);
  EXPECT_EQ(s.source, path);
  EXPECT_FALSE(s.text.empty());
  EXPECT_NE(s.text.find("[domain]"), std::string::npos);
  EXPECT_EQ(s.name, "chute W=50 mu=0.9 p=0.5");
  EXPECT_EQ(s.seed, 1u);
  EXPECT_EQ(s.domain, DomainKind::kChute);
  EXPECT_DOUBLE_EQ(s.width, 50.0);
  EXPECT_DOUBLE_EQ(s.height, 300.0);
  EXPECT_EQ(s.gravity, (granular::Vec2{0.0, -1.0}));
  EXPECT_EQ(s.grains, 3100);
  EXPECT_DOUBLE_EQ(s.eps_d, 0.1);
  EXPECT_DOUBLE_EQ(s.delta_cut, 3.0);
  EXPECT_DOUBLE_EQ(s.mass, 1.0);
  EXPECT_DOUBLE_EQ(s.mu, 0.9);
  EXPECT_DOUBLE_EQ(s.mu_wall, 0.9);
  EXPECT_EQ(s.collapse_model, CollapseModel::kTC);
  EXPECT_DOUBLE_EQ(s.tc, 1e-4);
  EXPECT_DOUBLE_EQ(s.v_threshold, 1e-6);
  EXPECT_EQ(s.collapse_count, 10000);
  EXPECT_DOUBLE_EQ(s.collapse_dt, 1e-9);
  EXPECT_TRUE(s.sieve);
  EXPECT_DOUBLE_EQ(s.p, 0.5);
  EXPECT_DOUBLE_EQ(s.inject_height, 250.0);
  EXPECT_EQ(s.inject_velocity, (granular::Vec2{0.0, -5.0}));
  EXPECT_EQ(s.inject_tries, 1000);
  EXPECT_EQ(s.init, InitKind::kLattice);
  EXPECT_DOUBLE_EQ(s.init_temperature, 1.0);
  EXPECT_DOUBLE_EQ(s.init_spacing, 1.0);
  EXPECT_DOUBLE_EQ(s.init_fill_height, 0.0);
  EXPECT_EQ(s.sync_every, 1000000u);
  EXPECT_DOUBLE_EQ(s.d_max(), 2.3);
  EXPECT_DOUBLE_EQ(s.d_min(), 1.7);
  EXPECT_TRUE(s.has_injection());
}

TEST(SceneDefaults, EmptyTextGivesStructDefaults) {
  const Scene s = granular::parse_scene("", "empty.toml");
  const Scene d;
  EXPECT_EQ(s.source, "empty.toml");
  EXPECT_EQ(s.domain, d.domain);
  EXPECT_EQ(s.width, d.width);
  EXPECT_EQ(s.height, d.height);
  EXPECT_EQ(s.gravity, d.gravity);
  EXPECT_EQ(s.grains, d.grains);
  EXPECT_EQ(s.eps_d, d.eps_d);
  EXPECT_EQ(s.mu, d.mu);
  EXPECT_EQ(s.collapse_model, d.collapse_model);
  EXPECT_EQ(s.sieve, d.sieve);
  EXPECT_EQ(s.p, d.p);
  EXPECT_EQ(s.inject_height, d.inject_height);
  EXPECT_EQ(s.init, d.init);
  EXPECT_EQ(s.seed, d.seed);
  EXPECT_EQ(s.sync_every, d.sync_every);
  EXPECT_NO_THROW(granular::validate(d));
}

TEST(SceneDefaults, EveryShippedSceneParses) {
  int n = 0;
  for (const auto& entry : fs::directory_iterator(kScenes)) {
    if (entry.path().extension() != ".toml") continue;
    ++n;
    SCOPED_TRACE(entry.path().string());
    Scene s;
    ASSERT_NO_THROW(s = granular::load_scene(entry.path().string()));
    EXPECT_FALSE(s.name.empty());
    EXPECT_EQ(s.seed, 1u);
  }
  EXPECT_GE(n, 6);
}

TEST(SceneDefaults, PaperChuteScenes) {
  struct Case {
    const char* file;
    double width;
    int grains;
    double mu;
    double height, inject_height;
  };
  // W = 100: more grains, a higher ceiling and band (docs/physics.md).
  for (const Case& c : {Case{"chute-w50-mu0.9-p0.5.toml", 50, 3100, 0.9, 300, 250},
                        Case{"chute-w50-mu0.95-p0.5.toml", 50, 3100, 0.95, 300, 250},
                        Case{"chute-w100-mu0.9-p0.5.toml", 100, 8000, 0.9, 500, 400},
                        Case{"chute-w100-mu0.95-p0.5.toml", 100, 8000, 0.95, 500, 400}}) {
    SCOPED_TRACE(c.file);
    const Scene s = granular::load_scene(kScenes + "/" + c.file);
    EXPECT_EQ(s.domain, DomainKind::kChute);
    EXPECT_DOUBLE_EQ(s.width, c.width);
    EXPECT_DOUBLE_EQ(s.height, c.height);
    EXPECT_EQ(s.gravity, (granular::Vec2{0.0, -1.0}));
    EXPECT_EQ(s.grains, c.grains);
    EXPECT_DOUBLE_EQ(s.eps_d, 0.1);
    EXPECT_DOUBLE_EQ(s.mu, c.mu);
    EXPECT_DOUBLE_EQ(s.mu_wall, c.mu);
    EXPECT_TRUE(s.sieve);
    EXPECT_DOUBLE_EQ(s.p, 0.5);
    EXPECT_EQ(s.collapse_model, CollapseModel::kTC);
    EXPECT_DOUBLE_EQ(s.tc, 1e-4);
    EXPECT_DOUBLE_EQ(s.inject_height, c.inject_height);
    EXPECT_EQ(s.init, InitKind::kLattice);
    EXPECT_DOUBLE_EQ(s.init_temperature, 1.0);
    EXPECT_DOUBLE_EQ(s.init_spacing, 1.0);
    EXPECT_EQ(s.seed, 1u);
  }
}

TEST(SceneDefaults, SmallExamples) {
  const Scene p = granular::load_scene(kScenes + "/periodic-elastic.toml");
  EXPECT_EQ(p.domain, DomainKind::kPeriodic);
  EXPECT_DOUBLE_EQ(p.width, 40.0);
  EXPECT_DOUBLE_EQ(p.height, 40.0);
  EXPECT_DOUBLE_EQ(p.mu, 1.0);
  EXPECT_DOUBLE_EQ(p.eps_d, 0.0);
  EXPECT_FALSE(p.has_gravity());
  EXPECT_EQ(p.grains, 200);
  EXPECT_EQ(p.init, InitKind::kRandom);
  EXPECT_FALSE(p.sieve);  // no [sieve] table: switched off for a non-chute domain
  EXPECT_FALSE(p.has_injection());

  const Scene b = granular::load_scene(kScenes + "/box-inelastic.toml");
  EXPECT_EQ(b.domain, DomainKind::kBox);
  EXPECT_TRUE(b.has_gravity());
  EXPECT_LT(b.mu, 1.0);
  EXPECT_FALSE(b.sieve);
  EXPECT_FALSE(b.has_injection());
}

// --- file, syntax, keys, types ----------------------------------------------------

TEST(SceneErrors, MissingFile) {
  EXPECT_EQ(load_error("/nonexistent/dir/scene.toml"), "/nonexistent/dir/scene.toml: cannot open scene file");
  const fs::path d = temp_dir("missing");
  EXPECT_EQ(load_error(d.string()), d.string() + ": cannot open scene file (not a regular file)");  // a directory
}

TEST(SceneErrors, LoadSetsSourceAndText) {
  const fs::path f = temp_dir("load") / "s.toml";
  const std::string text = "[domain]\nwidth = 60\n";
  write(f, text);
  const Scene s = granular::load_scene(f.string());
  EXPECT_EQ(s.source, f.string());
  EXPECT_EQ(s.text, text);
  EXPECT_DOUBLE_EQ(s.width, 60.0);  // integer accepted for a float key
}

TEST(SceneErrors, SyntaxError) {
  const std::string m = parse_error("[domain]\nwidth = = 3\n");
  EXPECT_EQ(m.rfind("scene.toml:2:", 0), 0u) << m;
  EXPECT_NE(m.find(": toml syntax error: "), std::string::npos) << m;
  EXPECT_TRUE(one_line(m)) << m;

  const std::string dup = parse_error("[grains]\ncount = 1\ncount = 2\n");
  EXPECT_EQ(dup.rfind("scene.toml:3:", 0), 0u) << dup;
  EXPECT_NE(dup.find("toml syntax error"), std::string::npos) << dup;

  const fs::path f = temp_dir("syntax") / "bad.toml";
  write(f, "[domain\n");
  const std::string lm = load_error(f.string());
  EXPECT_EQ(lm.rfind(f.string() + ":1:", 0), 0u) << lm;
}

// Texts that reach toml++ 3.3's internal checks: `[{a]` its parse_key()
// precondition (an assert, or with NDEBUG an assumption: undefined behaviour),
// `mass = 1.΢` (U+03A2) the unreachable default of its generated whitespace
// table. libgranular builds toml++ with those checks throwing
// (libgranular/src/toml_checked.hpp), so in every build type, Release and the
// asserting sanitizer build of run-tests.sh alike, each is one line, exit 2.
TEST(SceneErrors, TextsThatFailTheParsersInternalChecksAreOneLineErrors) {
  const std::string brace = parse_error("[{a]\n");
  EXPECT_EQ(brace.rfind("scene.toml: toml syntax error: not valid TOML (the parser's check `", 0), 0u) << brace;
  EXPECT_TRUE(one_line(brace)) << brace;
  for (const char* header : {"[[[1]]]\n", "[&\n", "[[=\n", "[grains]\n[{a]\n"}) {
    const std::string m = parse_error(header);
    EXPECT_NE(m.find("toml syntax error"), std::string::npos) << header << " -> " << m;
    EXPECT_TRUE(one_line(m)) << m;
  }

  const std::string greek = parse_error("[grains]\nmass = 1.\xce\xa2\n");
  EXPECT_EQ(greek.rfind("scene.toml:2:", 0), 0u) << greek;
  EXPECT_NE(greek.find("toml syntax error"), std::string::npos) << greek;
  EXPECT_TRUE(one_line(greek)) << greek;
  // The same code points where whitespace is asked for: after a value, and
  // after a multi-line string's line-ending backslash (§, U+00A7, is text).
  EXPECT_NE(parse_error("[grains]\nmass = 1 \xce\xa2\n").find("toml syntax error"), std::string::npos);
  EXPECT_EQ(parse_error("[scene]\nname = \"\"\"\\\n\xc2\xa7\"\"\"\n"), "<no error>");
  EXPECT_EQ(granular::parse_scene("[scene]\nname = \"\"\"\\\n\xc2\xa7\"\"\"\n", "s.toml").name, "\xc2\xa7");

  // From the command line (--set): a value that is not TOML is taken as a string,
  // then refused by the key's type.
  const Scene base = granular::parse_scene("[grains]\nmass = 1.0\n", "scene.toml");
  try {
    granular::set_scene_keys(base, {"grains.mass=[{a]"});
    ADD_FAILURE() << "grains.mass=[{a] accepted";
  } catch (const SceneError& e) {
    EXPECT_TRUE(one_line(e.what())) << e.what();
    EXPECT_NE(std::string(e.what()).find("grains.mass"), std::string::npos) << e.what();
  }
}

TEST(SceneErrors, UnknownKeysAndTables) {
  EXPECT_EQ(parse_error("[domain]\nwidht = 50\n"),
            "scene.toml: domain.widht: unknown key (known: kind, width, height, gravity)");
  EXPECT_EQ(parse_error("[collisions]\nrestitution = 0.9\n"),
            "scene.toml: collisions.restitution: unknown key (known: mu, mu_wall, collapse_model, tc, "
            "v_threshold, impulse_rule, collapse_count, collapse_dt)");
  EXPECT_EQ(parse_error("[chute]\nwidth = 50\n"),
            "scene.toml: chute: unknown table (known tables: scene, domain, grains, collisions, sieve, "
            "injection, init, engine, rest)");
  EXPECT_EQ(parse_error("width = 50\n"),
            "scene.toml: width: unknown key (known tables: scene, domain, grains, collisions, sieve, "
            "injection, init, engine, rest)");
  EXPECT_EQ(parse_error("[domain.walls]\nmu = 1\n"),
            "scene.toml: domain.walls: unknown key (known: kind, width, height, gravity)");
  EXPECT_EQ(parse_error("domain = 3\n"), "scene.toml: domain = 3: must be a table [domain]");
  // dotted keys are the same as tables
  EXPECT_DOUBLE_EQ(granular::parse_scene("domain.width = 60\n", "s.toml").width, 60.0);
}

TEST(SceneErrors, WrongType) {
  EXPECT_EQ(parse_error("[grains]\ncount = \"many\"\n"), "scene.toml: grains.count = \"many\": must be an integer");
  EXPECT_EQ(parse_error("[grains]\ncount = 3200.0\n"), "scene.toml: grains.count = 3200.0: must be an integer");
  EXPECT_EQ(parse_error("[domain]\nwidth = \"wide\"\n"), "scene.toml: domain.width = \"wide\": must be a number");
  EXPECT_EQ(parse_error("[domain]\nwidth = true\n"), "scene.toml: domain.width = true: must be a number");
  EXPECT_EQ(parse_error("[sieve]\nenabled = 1\n"), "scene.toml: sieve.enabled = 1: must be true or false");
  EXPECT_EQ(parse_error("[scene]\nname = 7\n"), "scene.toml: scene.name = 7: must be a string");
  EXPECT_EQ(parse_error("[init]\nfile = [\"a\"]\n"), "scene.toml: init.file = [\"a\"]: must be a string");
  EXPECT_EQ(parse_error("[domain]\ngravity = [1.0]\n"),
            "scene.toml: domain.gravity = [1.0]: must be an array of 2 numbers [x, y]");
  EXPECT_EQ(parse_error("[domain]\ngravity = [0, \"down\"]\n"),
            "scene.toml: domain.gravity = [0, \"down\"]: must be an array of 2 numbers [x, y]");
  EXPECT_EQ(parse_error("[injection]\nvelocity = 0.0\n"),
            "scene.toml: injection.velocity = 0.0: must be an array of 2 numbers [x, y]");
  EXPECT_EQ(parse_error("[domain]\nkind = 1\n"),
            "scene.toml: domain.kind = 1: must be a string, one of chute, periodic, box");
  // integers are accepted for float keys and in vectors
  const Scene s = granular::parse_scene("[domain]\nwidth = 60\ngravity = [0, -2]\n", "s.toml");
  EXPECT_DOUBLE_EQ(s.width, 60.0);
  EXPECT_EQ(s.gravity, (granular::Vec2{0.0, -2.0}));
}

TEST(SceneErrors, EnumNames) {
  EXPECT_EQ(parse_error("[domain]\nkind = \"tube\"\n"),
            "scene.toml: domain.kind = \"tube\": must be one of chute, periodic, box");
  EXPECT_EQ(parse_error("[collisions]\ncollapse_model = \"TC\"\n"),
            "scene.toml: collisions.collapse_model = \"TC\": must be one of none, tc, threshold");
  EXPECT_EQ(parse_error("[init]\nkind = \"hex\"\n"),
            "scene.toml: init.kind = \"hex\": must be one of lattice, random, file, compress");
  EXPECT_EQ(granular::parse_scene("[collisions]\ncollapse_model = \"threshold\"\n", "s").collapse_model,
            CollapseModel::kThreshold);
  EXPECT_EQ(granular::parse_scene("[collisions]\ncollapse_model = \"none\"\n", "s").collapse_model,
            CollapseModel::kNone);
}

// --- value constraints ------------------------------------------------------------

TEST(SceneConstraints, DomainSize) {
  EXPECT_EQ(parse_error("[domain]\nwidth = -3\n"), "scene.toml: domain.width = -3: must be > 0");
  EXPECT_EQ(parse_error("[domain]\nwidth = 0.0\n"), "scene.toml: domain.width = 0: must be > 0");
  EXPECT_EQ(parse_error("[domain]\nheight = -1.5\n"), "scene.toml: domain.height = -1.5: must be > 0");
  EXPECT_EQ(parse_error("[domain]\nwidth = inf\n"), "scene.toml: domain.width = inf: must be finite");
  EXPECT_EQ(parse_error("[domain]\nheight = nan\n"), "scene.toml: domain.height = nan: must be finite");
  EXPECT_EQ(parse_error("[domain]\ngravity = [0.0, -inf]\n"), "scene.toml: domain.gravity = [0, -inf]: must be finite");
  // the same rules apply to Scenes built in code
  Scene s;
  s.source = "code";
  s.width = -3;
  EXPECT_EQ(validate_error(s), "code: domain.width = -3: must be > 0");
}

TEST(SceneConstraints, DomainFitsGrains) {
  // chute/box: width >= 2 d_max (d_max = 2.3 with the default grains)
  EXPECT_EQ(parse_error("[domain]\nwidth = 4\n[grains]\ncount = 1\n"),
            "scene.toml: domain.width = 4: must be >= 2 * d_max = 4.6 for a chute domain");
  EXPECT_EQ(parse_error("[domain]\nkind = \"box\"\nwidth = 10\nheight = 4\n[grains]\ncount = 1\n"),
            "scene.toml: domain.height = 4: must be >= 2 * d_max = 4.6 for a box domain");
  // periodic: width and height >= 3 d_max (minimum-image cells)
  EXPECT_EQ(parse_error("[domain]\nkind = \"periodic\"\nwidth = 6\nheight = 40\n[grains]\ncount = 1\n"),
            "scene.toml: domain.width = 6: must be >= 3 * d_max = 6.9 for a periodic domain");
  EXPECT_EQ(parse_error("[domain]\nkind = \"periodic\"\nwidth = 40\nheight = 6.5\n[grains]\ncount = 1\n"),
            "scene.toml: domain.height = 6.5: must be >= 3 * d_max = 6.9 for a periodic domain");
  EXPECT_EQ(parse_error("[domain]\nkind = \"periodic\"\nwidth = 7\nheight = 7\n[grains]\ncount = 1\n"), "<no error>");
  // global area check
  EXPECT_EQ(parse_error("[domain]\nwidth = 10\nheight = 10\n[grains]\ncount = 100\neps_d = 0\n"
                        "[injection]\nheight = 5\n"),
            "scene.toml: grains.count = 100: the domain cannot hold them: mean grain area "
            "pi * (1 + eps_d^2/4) * count = 314.1592654 must be < 0.9069 * width * height = 90.69");
}

TEST(SceneConstraints, Grains) {
  EXPECT_EQ(parse_error("[grains]\ncount = 0\n"), "scene.toml: grains.count = 0: must be >= 1");
  EXPECT_EQ(parse_error("[grains]\ncount = -5\n"), "scene.toml: grains.count = -5: must be >= 1");
  EXPECT_EQ(parse_error("[grains]\ncount = 50000001\n"), "scene.toml: grains.count = 50000001: must be <= 50000000");
  EXPECT_EQ(parse_error("[grains]\ncount = 10000000000\n"),
            "scene.toml: grains.count = 10000000000: must be <= 50000000");
  EXPECT_EQ(parse_error("[grains]\neps_d = -0.1\n"), "scene.toml: grains.eps_d = -0.1: must be >= 0");
  EXPECT_EQ(parse_error("[grains]\ndelta_cut = 0\n"), "scene.toml: grains.delta_cut = 0: must be > 0");
  EXPECT_EQ(parse_error("[grains]\nmass = 0\n"), "scene.toml: grains.mass = 0: must be > 0");
  EXPECT_EQ(parse_error("[grains]\nmass = -1e-3\n"), "scene.toml: grains.mass = -0.001: must be > 0");
  // smallest diameter 2 - eps_d * delta_cut must stay >= 0.2
  EXPECT_EQ(parse_error("[grains]\ncount = 100\neps_d = 0.7\n"),
            "scene.toml: grains.eps_d = 0.7: no diameter may be below 0.2: need eps_d * delta_cut <= 1.8 "
            "(grains.delta_cut = 3, eps_d * delta_cut = 2.1)");
  EXPECT_EQ(parse_error("[grains]\ncount = 100\neps_d = 0.6\n"), "<no error>");  // exactly 1.8
  Scene s;
  s.source = "code";
  s.grains = 0;
  EXPECT_EQ(validate_error(s), "code: grains.count = 0: must be >= 1");
}

TEST(SceneConstraints, Collisions) {
  EXPECT_EQ(parse_error("[collisions]\nmu = 1.5\n"), "scene.toml: collisions.mu = 1.5: must be in (0, 1]");
  EXPECT_EQ(parse_error("[collisions]\nmu = 0\n"), "scene.toml: collisions.mu = 0: must be in (0, 1]");
  EXPECT_EQ(parse_error("[collisions]\nmu = 1\n"), "<no error>");
  EXPECT_EQ(parse_error("[collisions]\nmu_wall = -0.1\n"), "scene.toml: collisions.mu_wall = -0.1: must be in [0, 1]");
  EXPECT_EQ(parse_error("[collisions]\nmu_wall = 1.01\n"), "scene.toml: collisions.mu_wall = 1.01: must be in [0, 1]");
  EXPECT_EQ(parse_error("[collisions]\nmu_wall = 0\n"), "<no error>");
  EXPECT_EQ(parse_error("[collisions]\ntc = -1e-4\n"), "scene.toml: collisions.tc = -1e-4: must be >= 0");
  EXPECT_EQ(parse_error("[collisions]\nv_threshold = -1\n"), "scene.toml: collisions.v_threshold = -1: must be >= 0");
  EXPECT_EQ(parse_error("[collisions]\ncollapse_count = 1\n"),
            "scene.toml: collisions.collapse_count = 1: must be >= 2");
  EXPECT_EQ(parse_error("[collisions]\ncollapse_dt = 0\n"), "scene.toml: collisions.collapse_dt = 0: must be > 0");
}

TEST(SceneConstraints, SieveAndInjection) {
  EXPECT_EQ(parse_error("[sieve]\np = 1.5\n"), "scene.toml: sieve.p = 1.5: must be in [0, 1]");
  EXPECT_EQ(parse_error("[sieve]\np = -0.5\n"), "scene.toml: sieve.p = -0.5: must be in [0, 1]");
  const std::string periodic = "[domain]\nkind = \"periodic\"\nwidth = 40\nheight = 40\n[grains]\ncount = 200\n";
  // a sieve needs a chute; without a [sieve] table it is switched off
  EXPECT_FALSE(granular::parse_scene(periodic, "s").sieve);
  EXPECT_EQ(parse_error(periodic + "[sieve]\nenabled = true\n"),
            "scene.toml: sieve.enabled = true: only a chute has a sieve floor (domain.kind = \"periodic\"): "
            "set sieve.enabled = false or leave out [sieve]");
  EXPECT_EQ(parse_error(periodic + "[sieve]\np = 0.3\n"),
            "scene.toml: sieve.enabled = true: only a chute has a sieve floor (domain.kind = \"periodic\"): "
            "set sieve.enabled = false or leave out [sieve]");
  EXPECT_EQ(parse_error(periodic + "[sieve]\nenabled = false\n"), "<no error>");
  Scene box;
  box.source = "code";
  box.domain = DomainKind::kBox;
  EXPECT_EQ(validate_error(box),
            "code: sieve.enabled = true: only a chute has a sieve floor (domain.kind = \"box\"): "
            "set sieve.enabled = false or leave out [sieve]");
  box.sieve = false;
  EXPECT_EQ(validate_error(box), "<no error>");

  // injection height between d_max/2 and height - d_max/2 (d_max = 2.3)
  EXPECT_EQ(parse_error("[injection]\nheight = 299\n"),
            "scene.toml: injection.height = 299: must be in [1.15, 298.85] "
            "(d_max / 2 above the floor, d_max / 2 below domain.height)");
  EXPECT_EQ(parse_error("[injection]\nheight = 1\n"),
            "scene.toml: injection.height = 1: must be in [1.15, 298.85] "
            "(d_max / 2 above the floor, d_max / 2 below domain.height)");
  EXPECT_EQ(parse_error("[injection]\nheight = 298.85\n"), "<no error>");
  // ... only when grains are injected (chute, sieve on, p < 1)
  EXPECT_EQ(parse_error("[sieve]\np = 1\n[injection]\nheight = 399\n"), "<no error>");
  EXPECT_EQ(parse_error("[sieve]\nenabled = false\n[injection]\nheight = 1000\n"), "<no error>");
  EXPECT_EQ(parse_error("[injection]\nheight = nan\n"), "scene.toml: injection.height = nan: must be finite");
  EXPECT_EQ(parse_error("[injection]\nvelocity = [nan, 0]\n"),
            "scene.toml: injection.velocity = [nan, 0]: must be finite");
  EXPECT_EQ(parse_error("[injection]\ntries = 0\n"), "scene.toml: injection.tries = 0: must be >= 1");
}

TEST(SceneConstraints, Init) {
  EXPECT_EQ(parse_error("[init]\nspacing = 0.99\n"), "scene.toml: init.spacing = 0.99: must be >= 1");
  EXPECT_EQ(parse_error("[init]\ntemperature = -1\n"), "scene.toml: init.temperature = -1: must be >= 0");
  EXPECT_EQ(parse_error("[init]\nfill_height = -2\n"), "scene.toml: init.fill_height = -2: must be >= 0");
  EXPECT_EQ(parse_error("[init]\nfill_height = 500\n"),
            "scene.toml: init.fill_height = 500: must be <= domain.height = 300");
  EXPECT_EQ(parse_error("[init]\nkind = \"file\"\n"),
            "scene.toml: init.file = \"\": must be given when init.kind = \"file\"");
  const Scene s = granular::parse_scene("[init]\nkind = \"file\"\nfile = \"state.txt\"\n", "s.toml");
  EXPECT_EQ(s.init, InitKind::kFile);
  EXPECT_EQ(s.init_file, "state.txt");
}

TEST(SceneConstraints, SceneAndEngine) {
  EXPECT_EQ(parse_error("[scene]\nseed = -1\n"), "scene.toml: scene.seed = -1: must be >= 0");
  EXPECT_EQ(granular::parse_scene("[scene]\nseed = 0\n", "s").seed, 0u);
  EXPECT_EQ(granular::parse_scene("[scene]\nseed = 9223372036854775807\n", "s").seed, 9223372036854775807u);
  EXPECT_EQ(parse_error("[engine]\nsync_every = 0\n"), "scene.toml: engine.sync_every = 0: must be >= 1");
  Scene s;
  s.source = "code";
  s.sync_every = 0;
  EXPECT_EQ(validate_error(s), "code: engine.sync_every = 0: must be >= 1");
}

TEST(SceneConstraints, MessagesAreOneLine) {
  const std::string m = parse_error("[domain]\nkind = \"a\\nb\"\n");
  EXPECT_TRUE(one_line(m)) << m;
  EXPECT_EQ(m, "scene.toml: domain.kind = \"a\\nb\": must be one of chute, periodic, box");
}

// --- initial state files -------------------------------------------------------------

class InitialState : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = temp_dir(::testing::UnitTest::GetInstance()->current_test_info()->name()); }

  // A 3-grain periodic scene reading `file` (relative to the scene file).
  Scene scene(const std::string& file, int count = 3) {
    const fs::path p = dir_ / "scene.toml";
    write(p,
          "[domain]\nkind = \"periodic\"\nwidth = 20\nheight = 20\ngravity = [0, 0]\n"
          "[grains]\ncount = " +
              std::to_string(count) + "\n[init]\nkind = \"file\"\nfile = \"" + file + "\"\n");
    return granular::load_scene(p.string());
  }

  fs::path dir_;
};

TEST_F(InitialState, ReadsGrainsSkippingCommentsAndBlankLines) {
  write(dir_ / "state.txt",
        "# x y vx vy diameter\n"
        "\n"
        "0 1 0.5 -0.5 2.0\n"
        "  -3.5\t2   1e-1 +0 1.9   # trailing comment\n"
        "\r\n"
        "4 5 0 0 2.1\r\n");
  const auto g = granular::load_initial_state(scene("state.txt"));
  ASSERT_EQ(g.size(), 3u);
  EXPECT_EQ(g[0].r, (granular::Vec2{0, 1}));
  EXPECT_EQ(g[0].v, (granular::Vec2{0.5, -0.5}));
  EXPECT_DOUBLE_EQ(g[0].diameter, 2.0);
  EXPECT_EQ(g[1].r, (granular::Vec2{-3.5, 2}));
  EXPECT_EQ(g[1].v, (granular::Vec2{0.1, 0}));
  EXPECT_DOUBLE_EQ(g[1].diameter, 1.9);
  EXPECT_DOUBLE_EQ(g[2].diameter, 2.1);
}

TEST_F(InitialState, PathRelativeToSceneOrAbsolute) {
  write(dir_ / "sub" / "s.txt", "0 0 0 0 2\n");
  EXPECT_EQ(granular::load_initial_state(scene("sub/s.txt", 1)).size(), 1u);
  const std::string abs = (dir_ / "sub" / "s.txt").string();
  EXPECT_EQ(granular::load_initial_state(scene(abs, 1)).size(), 1u);
}

TEST_F(InitialState, WrongNumberOfFields) {
  write(dir_ / "state.txt", "# header\n0 0 0 0 2\n\n1 1 1\n");
  const std::string f = (dir_ / "state.txt").string();
  EXPECT_EQ(state_error(scene("state.txt")), f + ":4: expected 5 numbers \"x y vx vy diameter\", got 3");
  write(dir_ / "state.txt", "0 0 0 0 2 7\n");
  EXPECT_EQ(state_error(scene("state.txt")), f + ":1: expected 5 numbers \"x y vx vy diameter\", got 6");
}

TEST_F(InitialState, BadNumbers) {
  const std::string f = (dir_ / "state.txt").string();
  write(dir_ / "state.txt", "0 0 abc 0 2\n");
  EXPECT_EQ(state_error(scene("state.txt")), f + ":1: vx = abc: not a number");
  write(dir_ / "state.txt", "0 0 0 0 2\n0 1.5.2 0 0 2\n");
  EXPECT_EQ(state_error(scene("state.txt")), f + ":2: y = 1.5.2: not a number");
  write(dir_ / "state.txt", "inf 0 0 0 2\n");
  EXPECT_EQ(state_error(scene("state.txt")), f + ":1: x = inf: must be finite");
  write(dir_ / "state.txt", "0 0 0 0 2\n0 0 0 0 2\n1 1 0 0 -2\n");
  EXPECT_EQ(state_error(scene("state.txt")), f + ":3: diameter = -2: must be > 0");
  write(dir_ / "state.txt", "0 0 0 0 0\n");
  EXPECT_EQ(state_error(scene("state.txt")), f + ":1: diameter = 0: must be > 0");
}

TEST_F(InitialState, CountMustMatch) {
  const std::string f = (dir_ / "state.txt").string();
  const std::string s = (dir_ / "scene.toml").string();
  write(dir_ / "state.txt", "0 0 0 0 2\n1 1 0 0 2\n");
  EXPECT_EQ(state_error(scene("state.txt")), f + ": 2 grains, but grains.count = 3 (" + s + ")");
  write(dir_ / "state.txt", "0 0 0 0 2\n1 1 0 0 2\n2 2 0 0 2\n3 3 0 0 2\n");
  // Too many: refused at the first line beyond the count (reading stops there).
  EXPECT_EQ(state_error(scene("state.txt")), f + ":4: more grains than grains.count = 3 (" + s + ")");
}

TEST_F(InitialState, MissingFile) {
  const std::string f = (dir_ / "nope.txt").string();
  const std::string s = (dir_ / "scene.toml").string();
  EXPECT_EQ(state_error(scene("nope.txt")), f + ": cannot open initial state file (init.file in " + s + ")");
  Scene code;
  code.source = "code";
  EXPECT_EQ(state_error(code), "code: init.file = \"\": must be given when init.kind = \"file\"");
}
