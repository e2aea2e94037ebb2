// The built-in estimators' typed configs (granular/estimators/configs.hpp) and
// their typed option keys (option_keys.hpp):
//   - make_<name>(scene, config) and make_estimator(name, scene, text options)
//     with the same settings give the same options() and bit-identical
//     results on the same run (one code path: the text is parsed into the
//     config);
//   - every key's rule holds for a config built in code, with the one-line
//     message "estimator: key = value: rule";
//   - text is parsed by each key's declared type (an integer key refuses 2.5,
//     a float key takes 1), and option_types() declares every key.
#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <vector>

#include "estimator_test_util.hpp"
#include "granular/engine.hpp"
#include "granular/estimators/configs.hpp"
#include "granular/estimators/estimators.hpp"
#include "granular/scene.hpp"

namespace {

using namespace granular;
using namespace granular::estimators;
using granular::estimators::test::expect_config_error;
using granular::estimators::test::expect_same_arrays;

// A small chute with walls, a sieve, escapes and re-injection.
Scene small_chute() { return granular::estimators::test::small_chute(3); }

// Runs the two estimators side by side on one engine (same events, same
// samples) and compares what they give.
void expect_same_run(Estimator& typed, Estimator& text, const std::string& what) {
  EXPECT_EQ(typed.options(), text.options()) << what;
  EXPECT_EQ(typed.option_types(), text.option_types()) << what;
  Engine e(typed.scene());
  e.set_sample_interval(typed.sample_interval());
  e.run({.collisions = 20000});
  e.attach(&typed);
  e.attach(&text);
  e.run({.duration = 2.0});
  expect_same_arrays(typed.state(), text.state(), what + " state");
  expect_same_arrays(typed.results(), text.results(), what + " results");
}

// The common keys, set away from their defaults in both forms.
template <typename Config>
Config common(Config c) {
  c.grid.x0 = -10.0;
  c.grid.x1 = 10.0;
  c.grid.y0 = 0.0;
  c.grid.y1 = 60.0;
  c.grid.nx = 5;
  c.grid.ny = 12;
  c.window = 0.5;
  c.t0 = 0.25;
  c.slices = {20.0, 40.0};
  c.slice_width = 10.0;
  return c;
}
const Options kCommonText = {{"region", "-10,10,0,60"}, {"cells", "5,12"},    {"window", "0.5"}, {"t0", "0.25"},
                             {"slices", "20,40"},       {"slice_width", "10"}};

Options with(Options o, const Options& more) {
  for (const auto& [k, v] : more) o[k] = v;
  return o;
}

TEST(TypedConfigs, CommonOnlyEstimatorsMatchTheirTextForm) {
  const Scene s = small_chute();
  {
    auto a = make_profiles(s, common(ProfilesConfig{}));
    auto b = make_estimator("profiles", s, kCommonText);
    expect_same_run(*a, *b, "profiles");
  }
  {
    auto a = make_fabric(s, common(FabricConfig{}));
    auto b = make_estimator("fabric", s, kCommonText);
    expect_same_run(*a, *b, "fabric");
  }
  {
    auto a = make_stress(s, common(StressConfig{}));
    auto b = make_estimator("stress", s, kCommonText);
    expect_same_run(*a, *b, "stress");
  }
  {
    auto a = make_energy(s, common(EnergyConfig{}));
    auto b = make_estimator("energy", s, kCommonText);
    expect_same_run(*a, *b, "energy");
  }
}

TEST(TypedConfigs, SampledEstimatorsMatchTheirTextForm) {
  const Scene s = small_chute();
  {
    CorrelationConfig c = common(CorrelationConfig{});
    c.x0 = 1.0;
    c.y0 = 30.0;
    c.strip = 6.0;
    c.bin_width = 2.5;
    c.sample_interval = 0.05;
    auto a = make_correlation(s, c);
    auto b = make_estimator(
        "correlation", s,
        with(kCommonText, {{"origin", "1,30"}, {"strip", "6"}, {"bin_width", "2.5"}, {"sample_interval", "0.05"}}));
    expect_same_run(*a, *b, "correlation");
  }
  {
    DiffusionConfig c = common(DiffusionConfig{});
    c.x0 = 0.0;
    c.y0 = 50.0;
    c.tag_width = 3.0;
    c.lag_max = 1.0;
    c.sample_interval = 0.05;
    c.pair_distance = 2.5;
    auto a = make_diffusion(s, c);
    auto b = make_estimator("diffusion", s,
                            with(kCommonText, {{"origin", "0,50"},
                                               {"tag_width", "3"},
                                               {"lag_max", "1"},
                                               {"sample_interval", "0.05"},
                                               {"pair_distance", "2.5"}}));
    expect_same_run(*a, *b, "diffusion");
  }
  {
    FreeTimesConfig c = common(FreeTimesConfig{});
    c.bins_per_decade = 7;
    c.tau_lo = 1e-4;
    c.tau_hi = 10.0;
    c.path_lo = 1e-3;
    c.path_hi = 50.0;
    c.raw_cap = 500;
    c.attribute_end = true;
    auto a = make_free_times(s, c);
    auto b = make_estimator("free-times", s,
                            with(kCommonText, {{"bins_per_decade", "7"},
                                               {"tau_range", "1e-4,10"},
                                               {"path_range", "1e-3,50"},
                                               {"raw_cap", "500"},
                                               {"attribute", "end"}}));
    expect_same_run(*a, *b, "free-times");
  }
}

TEST(TypedConfigs, DefaultsAreTheTextDefaults) {
  const Scene s;  // the paper's chute: every default fits it
  EXPECT_EQ(make_stress(s)->options(), make_estimator("stress", s)->options());
  EXPECT_EQ(make_correlation(s)->options(), make_estimator("correlation", s)->options());
  EXPECT_EQ(make_diffusion(s)->options(), make_estimator("diffusion", s)->options());
  EXPECT_EQ(make_free_times(s)->options(), make_estimator("free-times", s)->options());
  // The grid left unset takes the scene's: the domain, cells about 2 x 4.
  const auto e = make_stress(s);
  EXPECT_EQ(e->options().at("region"), "-25,25,0,300");
  EXPECT_EQ(e->options().at("cells"), "25,75");
  EXPECT_EQ(make_free_times(s)->options().at("cells"), "1,1");  // free-times: one cell unless given
}

// A config built in code is held to every key's rule, with the key named.
TEST(TypedConfigs, RulesHoldForConfigsBuiltInCode) {
  const Scene s;
  const auto refused = [](auto make, const std::string& text) {
    try {
      make();
      ADD_FAILURE() << "accepted; wanted: " << text;
    } catch (const ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
    }
  };
  StressConfig st;
  st.window = -1.0;
  refused([&] { return make_stress(s, st); }, "stress: window = -1: must be > 0");
  ProfilesConfig pr;
  pr.slices = {500.0};
  refused([&] { return make_profiles(s, pr); }, "profiles: slices = 500: every height must lie in the region");
  EnergyConfig en;
  en.grid.x0 = 1.0;
  en.grid.x1 = 0.0;
  en.grid.y0 = 0.0;
  en.grid.y1 = 10.0;
  refused([&] { return make_energy(s, en); }, "energy: region = 1,0,0,10: must have x0 < x1");
  CorrelationConfig co;
  co.y0 = 400.0;
  refused([&] { return make_correlation(s, co); }, "correlation: origin = 0,400: must lie inside the domain");
  DiffusionConfig di;
  di.lag_max = 1e6;
  refused([&] { return make_diffusion(s, di); }, "diffusion: lag_max = 1000000: lag_max / sample_interval");
  FreeTimesConfig ft;
  ft.bins_per_decade = 0;
  refused([&] { return make_free_times(s, ft); }, "free-times: bins_per_decade = 0: must be an integer in [1, 10000]");
  ft.bins_per_decade = 20;
  ft.tau_lo = 2.0;
  ft.tau_hi = 1.0;
  refused([&] { return make_free_times(s, ft); }, "free-times: tau_range = 2,1: must be two numbers lo,hi");
}

// validate() says, without building the estimator, what the factory would
// refuse: "" for every default config, and for a broken one the very message
// make_<name> throws.
TEST(TypedConfigs, ValidateSaysWhatTheFactoryWouldRefuse) {
  const Scene s;
  EXPECT_EQ(validate(s, ProfilesConfig{}), "");
  EXPECT_EQ(validate(s, FabricConfig{}), "");
  EXPECT_EQ(validate(s, StressConfig{}), "");
  EXPECT_EQ(validate(s, EnergyConfig{}), "");
  EXPECT_EQ(validate(s, CorrelationConfig{}), "");
  EXPECT_EQ(validate(s, DiffusionConfig{}), "");
  EXPECT_EQ(validate(s, FreeTimesConfig{}), "");
  const auto same = [](const std::string& said, auto make, const std::string& text) {
    EXPECT_NE(said.find(text), std::string::npos) << said;
    try {
      make();
      ADD_FAILURE() << "the factory accepted what validate refused: " << said;
    } catch (const ConfigError& e) {
      EXPECT_EQ(said, e.what());
    }
  };
  StressConfig st;
  st.window = -1.0;
  same(
      validate(s, st), [&] { return make_stress(s, st); }, "stress: window = -1: must be > 0");
  CorrelationConfig co;
  co.y0 = 400.0;
  same(
      validate(s, co), [&] { return make_correlation(s, co); }, "correlation: origin = 0,400: must lie inside");
  FreeTimesConfig ft;
  ft.bins_per_decade = 0;
  same(
      validate(s, ft), [&] { return make_free_times(s, ft); }, "free-times: bins_per_decade = 0");
}

// An estimator of the common keys only (as a plug-in writes one), given a
// CommonConfig built in code: the base settles it.
class CommonOnly final : public Estimator {
 public:
  CommonOnly(const Scene& scene, const CommonConfig& c) : Estimator("common-only", scene, c, layout()) {}
  std::uint32_t needs() const override { return kNeedPoints; }

 protected:
  std::vector<NamedArray> evaluate(const Totals&) const override { return {}; }

 private:
  static Layout layout() {
    Layout l;
    l.add("points", Site::kWindow, 1, "", "points");
    return l;
  }
};

TEST(TypedConfigs, TheBaseSettlesACommonConfigBuiltInCode) {
  const Scene s;
  const CommonOnly e(s, CommonConfig{});
  EXPECT_EQ(e.grid(), make_stress(s)->grid());  // the scene's default grid
  EXPECT_EQ(e.options(), make_estimator("stress", s)->options());
  CommonConfig bad;
  bad.window = 0.0;
  EXPECT_THROW(CommonOnly(s, bad), ConfigError);
}

TEST(TypedOptions, TextIsParsedByTheKeysType) {
  const Scene s;
  expect_config_error("free-times", s, {{"bins_per_decade", "2.5"}},
                      "free-times: bins_per_decade = 2.5: must be an integer");
  expect_config_error("free-times", s, {{"raw_cap", "ten"}}, "free-times: raw_cap = ten: must be an integer");
  expect_config_error("free-times", s, {{"attribute", "middle"}},
                      "free-times: attribute = middle: must be start or end");
  expect_config_error("stress", s, {{"window", "abc"}}, "stress: window = abc: must be a number");
  expect_config_error("stress", s, {{"cells", "2.5,3"}}, "stress: cells = 2.5,3: counts must be integers");
  expect_config_error("diffusion", s, {{"origin", "1"}}, "diffusion: origin = 1: must be two numbers");
  // A float key written as a whole number is a float; an integer key written
  // with an integral exponent is that integer.
  EXPECT_EQ(make_estimator("stress", s, {{"window", "1"}})->config().window, 1.0);
  EXPECT_EQ(make_estimator("free-times", s, {{"raw_cap", "1e3"}})->options().at("raw_cap"), "1000");
}

TEST(TypedOptions, EveryKeyHasItsDeclaredType) {
  const Scene s;
  for (const RegistryEntry& r : registered_estimators()) {
    const auto e = make_estimator(r.name, s);
    ASSERT_EQ(e->option_types().size(), e->options().size()) << r.name;
    for (const auto& [k, v] : e->options()) EXPECT_EQ(e->option_types().count(k), 1u) << r.name << ": " << k;
    EXPECT_EQ(e->option_types().at("window"), OptionType::kFloat) << r.name;
    EXPECT_EQ(e->option_types().at("t0"), OptionType::kFloat) << r.name;
    EXPECT_EQ(e->option_types().at("cells"), OptionType::kIntegerList) << r.name;
    EXPECT_EQ(e->option_types().at("region"), OptionType::kFloatList) << r.name;
  }
  const auto f = make_estimator("free-times", s);
  EXPECT_EQ(f->option_types().at("bins_per_decade"), OptionType::kInteger);
  EXPECT_EQ(f->option_types().at("raw_cap"), OptionType::kInteger);
  EXPECT_EQ(f->option_types().at("attribute"), OptionType::kString);
  EXPECT_EQ(f->option_types().at("tau_range"), OptionType::kFloatList);
}

}  // namespace
