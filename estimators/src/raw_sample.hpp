// The free-times estimator's raw values (private): a uniform random sample of
// at most raw_cap of the run's flights, kept as a bottom-k sample over a
// 64-bit key per flight (docs/estimators.md, "free-times"). The key is a hash
// of where the flight began (flight_key), so which flights are kept does not
// depend on the order they arrive in: the sample of a union is the bottom k
// of the union of the samples (merge), and two passes over one trajectory
// keep the same flights. Which flights are offered (attribution to the
// region, censoring) is the estimator's.
#pragma once

#include <algorithm>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <tuple>
#include <vector>

#include "granular/large_pages.hpp"
#include "granular/vec.hpp"

namespace granular::estimators::detail {

struct RawEntry {
  double tau = 0, path = 0, chord = 0;
  std::uint64_t key = 0;  // the sample key: hash of the flight's start (flight_key)
  std::int64_t life = 0, window = 0;
  std::int8_t censored = 0;
  std::int8_t open = 0;  // a flight still open when the state was read
};

// splitmix64's finaliser: a bijection of 64-bit words whose output bits each
// depend on every input bit.
inline std::uint64_t mix64(std::uint64_t z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// The sample key of a flight that began at a pair collision at time t0 and
// the engine's position r0: a flight is identified by where it began (two
// grains of one collision have different positions), which every pass over
// the trajectory, and either half of a split run, sees with the same bits.
inline std::uint64_t flight_key(double t0, Vec2 r0) {
  std::uint64_t h = mix64(std::bit_cast<std::uint64_t>(t0) + 0x9e3779b97f4a7c15ULL);
  h = mix64(h ^ std::bit_cast<std::uint64_t>(r0.x));
  return mix64(h ^ std::bit_cast<std::uint64_t>(r0.y));
}

// The sample's order: by key (ties, which need equal 64-bit hashes, broken by
// the values so that the order stays total).
inline bool sample_before(const RawEntry& a, const RawEntry& b) {
  if (a.key != b.key) return a.key < b.key;  // (the tuple's first element, decided at once)
  return std::tie(a.window, a.tau, a.path, a.chord, a.censored, a.life) <
         std::tie(b.window, b.tau, b.path, b.chord, b.censored, b.life);
}

// The stored order: committed entries by window, then open ones; then by key.
inline bool stored_before(const RawEntry& a, const RawEntry& b) {
  if (a.open != b.open) return a.open < b.open;
  if (a.window != b.window) return a.window < b.window;
  return sample_before(a, b);
}

// A bottom-k sample being filled: every entry offered that can still be among
// the k first in sample_before order. `v` holds at most k + slack entries;
// when it overflows it is cut to the k first (nth_element) and the k-th
// becomes the threshold that later offers must beat. Cutting a superset of
// the k first to its k first gives them, so the threshold never drops an
// entry of the final sample.
// A sample's entries; storage of >= 4 MB is advised onto huge pages.
using RawEntries = granular::detail::large_vector<RawEntry>;

struct Sample {
  RawEntries v;        // a reserved sample of >= 4 MB is advised onto huge pages
  RawEntry threshold;  // valid when full
  bool full = false;

  // Offers e to the bottom-`cap` sample: one comparison with the threshold
  // once the sample is full, amortised O(1) otherwise.
  void offer(const RawEntry& e, std::size_t cap) {
    // (The key decides unless the two keys are equal.)
    if (cap == 0 || (full && (e.key > threshold.key || (e.key == threshold.key && !sample_before(e, threshold))))) {
      return;
    }
    const std::size_t limit = cap + std::max<std::size_t>(cap / 4, 64);
    // Reserved once (address space only: pages are touched as entries
    // arrive), so that filling the sample never moves it: growing it by
    // doubling copied every entry about twice over and evicted the engine's
    // working set from the caches. Larger samples still grow geometrically.
    // The reserved storage is advised onto huge pages (large_vector): filling
    // a sample of 10^6 entries (56 MB) then takes a few dozen page faults
    // instead of ~14000, which cost as much as the rest of the filling.
    if (v.capacity() < limit && v.size() == v.capacity()) {
      v.reserve(std::max(v.size() * 2, std::min<std::size_t>(limit, std::size_t{1} << 21)));
    }
    v.push_back(e);
    if (v.size() >= limit) cut(cap);
  }

  // The sample cut to its `cap` first entries (in no particular order).
  void cut(std::size_t cap) {
    if (v.size() <= cap) return;
    // A lambda, not the function's address: nth_element then inlines the
    // comparison instead of calling through a pointer per comparison.
    std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(cap - 1), v.end(),
                     [](const RawEntry& a, const RawEntry& b) { return sample_before(a, b); });
    threshold = v[cap - 1];
    v.resize(cap);
    full = true;
  }
};

}  // namespace granular::estimators::detail
