// LogAxis: logarithmic bins with exact edges and a table lookup instead of a
// logarithm per value. A Boost.Histogram axis (index / value / size /
// options), so it also works in boost::histogram::histogram.
//
// The edges are given (free-times: e_i = lo (hi/lo)^(i/nb), docs/estimators.md)
// and the bin of x is the one with e_b <= x < e_(b+1): the same index as
// boost::histogram::axis::variable over the same edges (tests compare them),
// -1 below lo (and for NaN), nb at or above hi. Cost: the binary exponent and
// the top mantissa bits of x pick a table entry (the bin of the smallest
// value with those bits); since bins are wider than a table slot, at most one
// or two comparisons with the edges above finish the search. No libm call, no
// data-dependent loop over the edges. Memory: one int32 per table slot,
// 2^kSubBits slots per octave of [lo, hi] (about 30 octaves x 2^sub_bits for
// the default 1e-6..1e3: 2 kB at 20 bins per decade).
#pragma once

#include <boost/histogram/axis/option.hpp>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <vector>

namespace granular::estimators::detail {

class LogAxis {
 public:
  LogAxis() = default;
  // edges: strictly increasing, positive and finite, at least two.
  explicit LogAxis(std::vector<double> edges) : edges_(std::move(edges)) {
    if (edges_.size() < 2 || !(edges_.front() > 0.0) || !std::isfinite(edges_.back())) {
      throw std::invalid_argument("LogAxis: needs at least two positive finite edges");
    }
    for (std::size_t i = 1; i < edges_.size(); ++i) {
      if (!(edges_[i] > edges_[i - 1])) throw std::invalid_argument("LogAxis: edges must increase strictly");
    }
    // Table slots of relative width <= 2^-sub_bits_ must be narrower than the
    // narrowest bin (ratio r = e_(b+1)/e_b): then a slot holds at most one
    // edge and one comparison finishes the search. Capped at 12 bits (a few
    // comparisons for bins narrower than 2.4e-4 in ratio).
    double r = std::numeric_limits<double>::infinity();
    for (std::size_t i = 1; i < edges_.size(); ++i) r = std::min(r, edges_[i] / edges_[i - 1]);
    sub_bits_ = 1;
    while (sub_bits_ < 12 && std::ldexp(1.0, -sub_bits_) >= r - 1.0) ++sub_bits_;
    shift_ = 52 - sub_bits_;
    key_lo_ = key(edges_.front());
    const std::uint64_t key_hi = key(edges_.back());
    table_.resize(std::size_t(key_hi - key_lo_) + 1);
    int b = 0;
    const int nb = size();
    for (std::uint64_t k = key_lo_; k <= key_hi; ++k) {
      // The smallest double with this key (the first slot starts at lo).
      const double x = std::max(std::bit_cast<double>(k << shift_), edges_.front());
      while (b < nb - 1 && x >= edges_[std::size_t(b) + 1]) ++b;
      table_[std::size_t(k - key_lo_)] = b;
    }
  }

  // The bin of x: -1 below the first edge (or NaN), size() at or above the last.
  int index(double x) const noexcept {
    if (!(x >= edges_.front())) return -1;
    if (x >= edges_.back()) return size();
    int b = table_[std::size_t(key(x) - key_lo_)];
    const int last = size() - 1;
    while (b < last && x >= edges_[std::size_t(b) + 1]) ++b;
    return b;
  }

  int size() const noexcept { return static_cast<int>(edges_.size()) - 1; }
  // Lower edge of bin i (i = size(): the upper edge of the last bin).
  double value(double i) const noexcept {
    const auto k = static_cast<std::size_t>(std::clamp(i, 0.0, double(size())));
    return edges_[k];
  }
  static constexpr unsigned options() noexcept {
    return boost::histogram::axis::option::underflow_t::value | boost::histogram::axis::option::overflow_t::value;
  }
  const std::vector<double>& edges() const noexcept { return edges_; }
  bool operator==(const LogAxis& o) const noexcept { return edges_ == o.edges_; }

 private:
  // Exponent and top mantissa bits of a positive double: monotone in x.
  std::uint64_t key(double x) const noexcept { return std::bit_cast<std::uint64_t>(x) >> shift_; }

  std::vector<double> edges_{1.0, 2.0};
  std::vector<std::int32_t> table_{0};
  int sub_bits_ = 1, shift_ = 51;
  std::uint64_t key_lo_ = std::bit_cast<std::uint64_t>(1.0) >> 51;
};

}  // namespace granular::estimators::detail
