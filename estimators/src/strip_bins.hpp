// The correlation estimator's bins (private): the strip's bins as a
// Boost.Histogram axis, and the raw sums each bin keeps over one sample's
// grains (docs/estimators.md, "correlation").
#pragma once

#include <boost/histogram/axis/option.hpp>
#include <boost/histogram/histogram.hpp>
#include <boost/histogram/make_histogram.hpp>
#include <boost/histogram/sample.hpp>
#include <boost/histogram/storage_adaptor.hpp>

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

using StripHistogram =
    boost::histogram::histogram<std::tuple<CentredAxis>, boost::histogram::dense_storage<VelocitySums>>;

}  // namespace granular::estimators::detail
