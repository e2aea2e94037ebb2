// The per-sample histograms of the sampled estimators (private), one
// mechanism for both: a Boost.Histogram with one axis over dense_storage of a
// raw-sum cell (plain sums, no running means, so two cells add exactly),
// filled with sample(...) once per grain or tracer in a sample, then each
// cell added into the estimator's per-window arrays.
//   - correlation: the strip's bins along x (CentredAxis), cells of the
//     grains' velocity sums (VelocitySums; docs/estimators.md, "correlation");
//   - diffusion: the lag since tagging in samples (LagAxis), cells of the
//     tracers' and pairs' displacement sums (LagSums; "diffusion").
#pragma once

#include <boost/histogram/axis/integer.hpp>
#include <boost/histogram/axis/option.hpp>
#include <boost/histogram/histogram.hpp>
#include <boost/histogram/make_histogram.hpp>
#include <boost/histogram/sample.hpp>
#include <boost/histogram/storage_adaptor.hpp>

#include <array>
#include <cmath>
#include <tuple>

namespace granular::estimators::detail {

// The strip's bins as a Boost.Histogram axis: x (the offset from x0) lies in
// bin b = floor(x / w + 1/2) - k_min, so bin centres sit at (k_min + b) w;
// no under- or overflow bin (grains outside the kept bins are not counted).
class CentredAxis {
 public:
  CentredAxis(double inv_w, int k_min, int bins) : inv_w_(inv_w), k_min_(k_min), bins_(bins) {}
  boost::histogram::axis::index_type index(double x) const noexcept {
    const int b = static_cast<int>(std::floor(x * inv_w_ + 0.5)) - k_min_;
    return b < 0 ? -1 : (b >= bins_ ? bins_ : b);  // -1 / size(): outside (dropped by the histogram)
  }
  boost::histogram::axis::index_type size() const noexcept { return bins_; }
  static constexpr unsigned options() noexcept { return boost::histogram::axis::option::none_t::value; }
  double value(double i) const noexcept { return (double(k_min_) + i - 0.5) / inv_w_; }  // lower edge
  bool operator==(const CentredAxis& o) const noexcept {
    return inv_w_ == o.inv_w_ && k_min_ == o.k_min_ && bins_ == o.bins_;
  }

 private:
  double inv_w_ = 1.0;
  int k_min_ = 0, bins_ = 1;
};

// One bin's sums over the grains of one sample: raw sums only (no running
// means), so that two are added exactly; filled with sample(v_x, v_y).
struct VelocitySums {
  double n = 0.0, sx = 0.0, sy = 0.0, sxx = 0.0, syy = 0.0;
  void operator()(double vx, double vy) noexcept {
    n += 1.0;
    sx += vx;
    sy += vy;
    sxx += vx * vx;
    syy += vy * vy;
  }
  VelocitySums& operator+=(const VelocitySums& o) noexcept {
    n += o.n, sx += o.sx, sy += o.sy, sxx += o.sxx, syy += o.syy;
    return *this;
  }
  bool operator==(const VelocitySums& o) const noexcept = default;
};

// A one-axis histogram of raw-sum cells: the type both estimators fill.
template <class Axis, class Cell>
using SampleHistogram = boost::histogram::histogram<std::tuple<Axis>, boost::histogram::dense_storage<Cell>>;

using StripHistogram = SampleHistogram<CentredAxis, VelocitySums>;

// Diffusion's lags as a Boost.Histogram axis: lag k (samples since the tag)
// in bin k, k = 0 .. lags - 1; no under- or overflow bin.
using LagAxis =
    boost::histogram::axis::integer<int, boost::histogram::axis::null_type, boost::histogram::axis::option::none_t>;

// One lag's sums over the tracers measured at that lag in one sample, in the
// order of diffusion's per-lag fields: tracers, sum |dx|, sum dx^2, sum dy,
// pairs, sum |x_i - x_j|, sum |r_i - r_j|, sum (|r_i - r_j| - d0),
// sum [partner still nearest]. Filled with sample(dx, dy, paired, px, d, d0,
// still_nearest) (px = x_j - x_i, d = |r_j - r_i|, d0 = d at the tag; the
// pair's values are ignored when !paired): one signature, as Boost.Histogram
// reads the sample's arguments from it.
struct LagSums {
  static constexpr int kFields = 9;
  std::array<double, kFields> s{};
  void operator()(double dx, double dy, bool paired, double px, double d, double d0, bool still_nearest) noexcept {
    s[0] += 1.0;
    s[1] += std::abs(dx);
    s[2] += dx * dx;
    s[3] += dy;
    if (!paired) return;
    s[4] += 1.0;
    s[5] += std::abs(px);
    s[6] += d;
    s[7] += d - d0;
    if (still_nearest) s[8] += 1.0;
  }
  LagSums& operator+=(const LagSums& o) noexcept {
    for (int f = 0; f < kFields; ++f) s[std::size_t(f)] += o.s[std::size_t(f)];
    return *this;
  }
  bool operator==(const LagSums& o) const noexcept = default;
};

using LagHistogram = SampleHistogram<LagAxis, LagSums>;

}  // namespace granular::estimators::detail
