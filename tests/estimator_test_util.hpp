// Helpers shared by the estimator tests: the small chute they run on,
// comparing named-array lists and checking that a bad option is refused with
// the expected message.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "granular/estimators/estimator.hpp"
#include "granular/scene.hpp"

namespace granular::estimators::test {

// A small chute (the W = 50 chute's rules, scaled down): walls, a sieve,
// escapes and re-injection, 250 grains in 20 x 80, the TC collapse model.
inline Scene small_chute(std::uint64_t seed) {
  Scene s;
  s.name = "small chute";
  s.width = 20.0;
  s.height = 80.0;
  s.grains = 250;
  s.inject_height = 60.0;
  s.inject_velocity = {0.0, -3.0};
  s.collapse_model = CollapseModel::kTC;
  s.seed = seed;
  return s;
}

// Bit-equal lists (names, shapes, integers, doubles; NaN equals NaN).
inline void expect_same_arrays(const std::vector<NamedArray>& a, const std::vector<NamedArray>& b,
                               const std::string& what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].name, b[i].name) << what;
    EXPECT_EQ(a[i].shape, b[i].shape) << what << ": " << a[i].name;
    EXPECT_EQ(a[i].i64, b[i].i64) << what << ": " << a[i].name;
    ASSERT_EQ(a[i].f64.size(), b[i].f64.size()) << what << ": " << a[i].name;
    for (std::size_t k = 0; k < a[i].f64.size(); ++k) {
      if (std::isnan(a[i].f64[k]) && std::isnan(b[i].f64[k])) continue;
      ASSERT_EQ(a[i].f64[k], b[i].f64[k]) << what << ": " << a[i].name << "[" << k << "]";
    }
  }
}

// Equal names, shapes and integers; doubles within tol times each array's
// largest magnitude (NaN equals NaN).
inline void expect_close_arrays(const std::vector<NamedArray>& a, const std::vector<NamedArray>& b, double tol,
                                const std::string& what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (std::size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].name, b[i].name) << what;
    ASSERT_EQ(a[i].shape, b[i].shape) << what << " " << a[i].name;
    EXPECT_EQ(a[i].i64, b[i].i64) << what << " " << a[i].name;
    double scale = 1e-300, worst = 0;
    for (std::size_t k = 0; k < a[i].f64.size(); ++k) {
      const double u = a[i].f64[k], v = b[i].f64[k];
      if (std::isnan(u) && std::isnan(v)) continue;
      scale = std::max(scale, std::abs(u));
      worst = std::max(worst, std::abs(u - v));
    }
    EXPECT_LE(worst, tol * scale) << what << " " << a[i].name;
  }
}

// make_estimator(name, scene, options) throws ConfigError whose message contains text.
inline void expect_config_error(const std::string& name, const Scene& scene, const Options& options,
                                const std::string& text) {
  try {
    make_estimator(name, scene, options);
    FAIL() << text;
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
  }
}

}  // namespace granular::estimators::test
