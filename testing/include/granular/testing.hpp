// granular testing — GoogleTest assertions and matchers for statistical
// validation tests (target granular::testing; docs/testing.md).
//
//   #include <granular/testing.hpp>
//   using namespace granular::testing;
//   const RunOutput run = run_estimators(scene, {.transient = 2e6, .collisions = 1e7,
//                                               .estimators = "energy"});
//   EXPECT_TRUE(within_sigma(run.get("energy", "temperature", 0), {1.0, 0.0, "theory"}, 3.0));
//   EXPECT_THAT(run.get("energy", "temperature", 0), WithinSigmaOf(Reference{1.0}, 3.0));
//   EXPECT_THAT(ks_test(sample, cdf), PValueAbove(1e-3));
//
// Everything std-only (the measurements, compare, chi^2, KS, run_estimators)
// is in granular/testing/statistics.hpp and granular/testing/run.hpp.
#pragma once

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <ostream>

#include "granular/testing/run.hpp"
#include "granular/testing/statistics.hpp"

namespace granular::testing {

inline void PrintTo(const Measurement& m, std::ostream* os) {
  *os << (m.what.empty() ? "measurement" : m.what) << " = " << m.value << " +- " << m.error;
  if (!m.converged) *os << " (error not converged)";
}

inline void PrintTo(const GoodnessOfFit& g, std::ostream* os) { *os << g.message; }

// Success when compare(m, r, tol) passes; the message has the numbers either way.
inline ::testing::AssertionResult within_sigma(const Measurement& m, const Reference& r, const Tolerance& tol) {
  const Comparison c = compare(m, r, tol);
  return (c.pass ? ::testing::AssertionSuccess() : ::testing::AssertionFailure()) << c.message;
}
inline ::testing::AssertionResult within_sigma(const Measurement& m, const Reference& r, double n_sigma = 3.0) {
  return within_sigma(m, r, Tolerance{.n_sigma = n_sigma});
}
inline ::testing::AssertionResult within_sigma(const Measurement& a, const Measurement& b, const Tolerance& tol) {
  const Comparison c = compare(a, b, tol);
  return (c.pass ? ::testing::AssertionSuccess() : ::testing::AssertionFailure()) << c.message;
}
inline ::testing::AssertionResult within_sigma(const Measurement& a, const Measurement& b, double n_sigma = 3.0) {
  return within_sigma(a, b, Tolerance{.n_sigma = n_sigma});
}
// Success when the goodness of fit's p-value exceeds p_min.
inline ::testing::AssertionResult p_value_above(const GoodnessOfFit& g, double p_min) {
  return (g.p_value > p_min ? ::testing::AssertionSuccess() : ::testing::AssertionFailure())
         << g.message << (g.p_value > p_min ? " > " : " <= ") << p_min;
}

// --- matchers (EXPECT_THAT) -------------------------------------------------------

namespace detail {

class WithinSigmaMatcher {
 public:
  using is_gtest_matcher = void;
  WithinSigmaMatcher(Reference r, Tolerance tol) : r_(std::move(r)), tol_(tol) {}
  bool MatchAndExplain(const Measurement& m, std::ostream* os) const {
    const Comparison c = compare(m, r_, tol_);
    if (os != nullptr) *os << c.message;
    return c.pass;
  }
  void DescribeTo(std::ostream* os) const {
    *os << "is within " << tol_.n_sigma << " sigma of " << r_.value;
    if (r_.error > 0.0) *os << " +- " << r_.error;
  }
  void DescribeNegationTo(std::ostream* os) const {
    *os << "is not within " << tol_.n_sigma << " sigma of " << r_.value;
  }

 private:
  Reference r_;
  Tolerance tol_;
};

class PValueMatcher {
 public:
  using is_gtest_matcher = void;
  explicit PValueMatcher(double p_min) : p_min_(p_min) {}
  bool MatchAndExplain(const GoodnessOfFit& g, std::ostream* os) const {
    if (os != nullptr) *os << g.message;
    return g.p_value > p_min_;
  }
  void DescribeTo(std::ostream* os) const { *os << "has a p-value above " << p_min_; }
  void DescribeNegationTo(std::ostream* os) const { *os << "has a p-value of at most " << p_min_; }

 private:
  double p_min_;
};

}  // namespace detail

// EXPECT_THAT(measurement, WithinSigmaOf(Reference{value, error}, 3.0)).
inline ::testing::Matcher<const Measurement&> WithinSigmaOf(Reference r, double n_sigma = 3.0) {
  return detail::WithinSigmaMatcher(std::move(r), Tolerance{.n_sigma = n_sigma});
}
inline ::testing::Matcher<const Measurement&> WithinSigmaOf(Reference r, const Tolerance& tol) {
  return detail::WithinSigmaMatcher(std::move(r), tol);
}
// EXPECT_THAT(ks_test(...), PValueAbove(1e-3)).
inline ::testing::Matcher<const GoodnessOfFit&> PValueAbove(double p_min) { return detail::PValueMatcher(p_min); }

}  // namespace granular::testing
