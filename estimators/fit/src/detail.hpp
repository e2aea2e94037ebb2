// granular fits — private helpers shared by the fit sources (not installed).
#pragma once

#include <cstddef>
#include <cstdint>
#include <functional>
#include <random>
#include <span>
#include <string>
#include <vector>

#include "granular/fit/result.hpp"

namespace granular::fit::detail {

// The generator of bootstrap replicate r: independent of thread scheduling.
std::mt19937_64 replicate_rng(std::uint64_t seed, std::uint64_t r);

// Uniform integer in [0, n) by the multiply-shift map (Lemire), and a uniform
// double in (0, 1): both defined by us, so a seed gives the same numbers with
// every standard library (std::uniform_*_distribution is implementation-defined).
inline std::uint64_t bounded(std::mt19937_64& rng, std::uint64_t n) {
  return static_cast<std::uint64_t>((static_cast<unsigned __int128>(rng()) * n) >> 64);
}
inline double uniform_open(std::mt19937_64& rng) { return (static_cast<double>(rng() >> 11) + 0.5) * 0x1.0p-53; }

// Runs body(i, worker) for i in [0, n) on `threads` threads (0: all cores);
// worker is in [0, used threads). Exceptions are rethrown on the caller.
unsigned thread_count(unsigned requested, std::size_t n);
void parallel_for(std::size_t n, unsigned threads, const std::function<void(std::size_t, unsigned)>& body);

// Linear-interpolation quantile (type 7) of unsorted values.
double quantile(std::vector<double> v, double q);
double sample_sd(std::span<const double> v);

// Fills e.low/high/level from the percentile interval of `replicates`.
void set_percentile_interval(Estimate& e, const std::vector<double>& replicates, double level,
                             const std::string& method);
// value -+ z sigma.
void set_normal_interval(Estimate& e, double level, const std::string& method);

void validate_level(double level, const std::string& where);

std::string fmt(double x, int precision = 4);

}  // namespace granular::fit::detail
