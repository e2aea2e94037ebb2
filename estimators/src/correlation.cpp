// correlation: the equal-time velocity correlation across the column,
// <dv_a(r0) dv_a(r)> along x from a chosen point, against (x - x0)/W (paper
// Fig. 2a; definitions in docs/estimators.md, "correlation").
//
// From scheduled samples (the absolute times k * sample_interval; samples at
// other times are ignored): the grains whose centres lie in the strip
// |y - y0| <= strip/2 are put in bins of width bin_width along x, bin k
// covering [x0 + (k - 1/2) w, x0 + (k + 1/2) w) (so the reference bin k = 0 is
// centred on x0 and bin centres sit at x0 + k w; the bins kept are those that
// overlap the domain). For every sample and bin b the raw sums over the pairs
// (i in the reference bin, j in bin b, j != i) are added to the sample's
// window: the pair count, sum v_i, sum v_j, sum v_i v_j (x and y). With
// <.> the average over all pairs of the run,
//
//     C_b = <v_i v_j> - <v_i><v_j>,
//
// a covariance about the run's mean velocity at each place (dv = v - <v>),
// and a pure function of the sums, so the jackknife error bars apply. The
// normalisation is the variance at the reference, <dv^2>(r0) over the grains
// of the reference bin. C at b = 0 is over distinct pairs in the reference bin
// (not the variance).
//
// Every sum is per sample, so merge() is exact in every case (halves of a run
// in time, or replicas).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <tuple>
#include <vector>

#include "granular/estimators/configs.hpp"
#include "granular/estimators/estimator.hpp"
#include "bins.hpp"
#include "granular/estimators/option_keys.hpp"

namespace granular::estimators {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr const char* kName = "correlation";

// The bins kept: k_min .. k_max (reference k = 0), those that overlap the
// domain; nullopt above 1e5.
struct Bins {
  int k_min = 0, k_max = 0;
  int count() const { return k_max - k_min + 1; }
};
std::optional<Bins> bins_of(const Scene& scene, const CorrelationConfig& c) {
  const double half = 0.5 * scene.width;
  // In a periodic box x - x0 is taken as the minimum image, in [-W/2, W/2].
  const double xc = scene.domain == DomainKind::kPeriodic ? 0.0 : c.x0;
  const double lo = std::floor((-half - xc) / c.bin_width - 0.5) + 1.0;
  const double hi = std::ceil((half - xc) / c.bin_width + 0.5) - 1.0;
  if (!(hi - lo + 1.0 <= 1e5)) return std::nullopt;
  return Bins{static_cast<int>(lo), static_cast<int>(hi)};
}

// The keys of CorrelationConfig, each declared once.
const OptionKeys<CorrelationConfig>& own_keys() {
  using C = CorrelationConfig;
  static const OptionKeys<C> keys({
      point_key<C>("origin", &C::x0, &C::y0),
      number_key<C>("strip", &C::strip, positive, "must be > 0 (length)"),
      [] {
        OptionKey<C> k = number_key<C>("bin_width", &C::bin_width, positive, "must be > 0 (length)");
        k.settle = [](const Scene& scene, C& c) -> std::string {
          if (!(c.bin_width > 0.0)) return "must be > 0 (length)";
          return bins_of(scene, c) ? "" : "more than 1e5 bins across the width";
        };
        return k;
      }(),
      number_key<C>("sample_interval", &C::sample_interval, positive, "must be > 0 (time)"),
  });
  return keys;
}

using detail::CentredAxis;
using detail::StripHistogram;
using detail::VelocitySums;

// Window record offsets.
struct Offsets {
  int samples = 0, pairs = 0, vi = 0, vj = 0, vivj = 0, n = 0, v = 0, ref = 0;
};
// Reference-bin sums: grains, sum vx, sum vy, sum vx^2, sum vy^2.
enum Ref : int { kRefN = 0, kRefVx, kRefVy, kRefVxx, kRefVyy, kRefFields };

Layout correlation_layout(int nb, Offsets& off) {
  Layout l;
  off.samples = l.add("samples", Site::kWindow, 1, "", "samples used (times k * sample_interval)");
  off.pairs = l.add("pair_count", Site::kWindow, nb, "", "per bin b: pairs (i in the reference bin, j in b, j != i)");
  off.vi = l.add("pair_sum_vi", Site::kWindow, 2 * nb, "length/time", "per bin b (x, y): sum over pairs of v_i");
  off.vj = l.add("pair_sum_vj", Site::kWindow, 2 * nb, "length/time", "per bin b (x, y): sum over pairs of v_j");
  off.vivj = l.add("pair_sum_vivj", Site::kWindow, 2 * nb, "length^2/time^2",
                   "per bin b (x, y): sum over pairs of v_i,a v_j,a");
  off.n = l.add("bin_n", Site::kWindow, nb, "", "per bin: grains in the strip and bin, summed over samples");
  off.v = l.add("bin_sum_v", Site::kWindow, 2 * nb, "length/time", "per bin (x, y): sum of v over those grains");
  off.ref = l.add("ref_sums", Site::kWindow, kRefFields, "",
                  "reference bin: grains, sum vx, sum vy [length/time], sum vx^2, sum vy^2 [length^2/time^2]");
  return l;
}

Layout correlation_layout(int nb) {
  Offsets off;
  return correlation_layout(nb, off);
}
Offsets correlation_offsets(int nb) {
  Offsets off;
  correlation_layout(nb, off);
  return off;
}

class Correlation final : public Estimator {
 public:
  Correlation(const Scene& scene, const Options& options)
      : Correlation(scene, own_keys().parse(kName, scene, options)) {}
  Correlation(const Scene& scene, const CorrelationConfig& config)
      : Correlation(scene, settled(own_keys(), kName, scene, config), 0) {}

  std::uint32_t needs() const override { return kNeedSamples; }
  double sample_interval() const override { return cfg_.sample_interval; }

  void on_state_sample(const Sample& s, std::int64_t window, Sums& out) override {
    const double r = s.time / cfg_.sample_interval;
    if (!(std::abs(r - std::round(r)) <= 1e-6)) return;  // not one of this estimator's sample times
    const int nb = bins_.count();
    const int ref = -bins_.k_min;
    if (!strip_) {
      strip_.emplace(boost::histogram::make_histogram_with(boost::histogram::dense_storage<VelocitySums>(),
                                                           CentredAxis(1.0 / cfg_.bin_width, bins_.k_min, nb)));
    }
    StripHistogram& h = *strip_;
    h.reset();
    const double half = 0.5 * cfg_.strip;
    for (std::size_t i = 0; i < s.r.size(); ++i) {
      const Vec2 p = s.r[i];
      if (!(std::abs(wrap_y(p.y - cfg_.y0)) <= half)) continue;
      h(wrap_x(p.x - cfg_.x0), boost::histogram::sample(s.v[i].x, s.v[i].y));
    }
    double* w = out.window(window);
    w[off_.samples] += 1.0;
    const VelocitySums& rb = h.at(ref);
    const double nr = rb.n, rx = rb.sx, ry = rb.sy;
    double* q = w + off_.ref;
    q[kRefN] += nr;
    q[kRefVx] += rx;
    q[kRefVy] += ry;
    q[kRefVxx] += rb.sxx;
    q[kRefVyy] += rb.syy;
    for (int b = 0; b < nb; ++b) {
      const VelocitySums& c = h.at(b);
      w[off_.n + b] += c.n;
      w[off_.v + 2 * b] += c.sx;
      w[off_.v + 2 * b + 1] += c.sy;
      if (nr == 0.0 || c.n == 0.0) continue;
      if (b == ref) {  // distinct pairs within the reference bin
        w[off_.pairs + b] += nr * (nr - 1.0);
        w[off_.vi + 2 * b] += rx * (nr - 1.0);
        w[off_.vi + 2 * b + 1] += ry * (nr - 1.0);
        w[off_.vj + 2 * b] += rx * (nr - 1.0);
        w[off_.vj + 2 * b + 1] += ry * (nr - 1.0);
        w[off_.vivj + 2 * b] += rx * rx - rb.sxx;
        w[off_.vivj + 2 * b + 1] += ry * ry - rb.syy;
      } else {
        w[off_.pairs + b] += nr * c.n;
        w[off_.vi + 2 * b] += rx * c.n;
        w[off_.vi + 2 * b + 1] += ry * c.n;
        w[off_.vj + 2 * b] += nr * c.sx;
        w[off_.vj + 2 * b + 1] += nr * c.sy;
        w[off_.vivj + 2 * b] += rx * c.sx;
        w[off_.vivj + 2 * b + 1] += ry * c.sy;
      }
    }
  }

 protected:
  std::vector<NamedArray> evaluate(const Totals& t) const override {
    const int nb = bins_.count();
    const std::size_t B = std::size_t(nb);
    const double* w = t.window();
    const double* q = w + off_.ref;
    const auto var = [](double n, double s, double ss) {
      if (!(n > 1.0)) return kNaN;
      const double m = s / n;
      return ss / n - m * m;
    };
    const double var_x = var(q[kRefN], q[kRefVx], q[kRefVxx]);
    const double var_y = var(q[kRefN], q[kRefVy], q[kRefVyy]);
    std::vector<double> x(B), xi(B), cx(B), cy(B), nx(B), ny(B), occ(B), vel(2 * B);
    std::vector<std::int64_t> pairs(B);
    const double samples = w[off_.samples];
    for (std::size_t b = 0; b < B; ++b) {
      const double k = double(bins_.k_min + int(b));
      x[b] = cfg_.x0 + k * cfg_.bin_width;
      xi[b] = k * cfg_.bin_width / scene().width;
      const double P = w[off_.pairs + b];
      pairs[b] = static_cast<std::int64_t>(std::llround(P));
      double c[2] = {kNaN, kNaN};
      if (P > 0.0) {
        for (int a = 0; a < 2; ++a) {
          const double mi = w[off_.vi + 2 * b + a] / P, mj = w[off_.vj + 2 * b + a] / P;
          c[a] = w[off_.vivj + 2 * b + a] / P - mi * mj;
        }
      }
      cx[b] = c[0];
      cy[b] = c[1];
      nx[b] = var_x > 0.0 ? c[0] / var_x : kNaN;
      ny[b] = var_y > 0.0 ? c[1] / var_y : kNaN;
      const double n = w[off_.n + b];
      occ[b] = samples > 0.0 ? n / samples : kNaN;
      vel[2 * b] = n > 0.0 ? w[off_.v + 2 * b] / n : kNaN;
      vel[2 * b + 1] = n > 0.0 ? w[off_.v + 2 * b + 1] / n : kNaN;
    }
    std::vector<NamedArray> out;
    const Shape s1({B}, {"bin"}), s2({B, 2}, {"bin", "component"}, {"x", "y"});
    out.push_back(make_array("x", s1, x, "length", "bin centres x0 + k bin_width"));
    out.push_back(make_array("xi", s1, xi, "", "(x - x0) / W, W the scene's width (paper Fig. 2a abscissa)"));
    out.push_back(make_int_array("pairs", s1, pairs, "", "pairs (i in the reference bin, j in the bin, j != i)"));
    out.push_back(
        make_array("cvx", s1, cx, "length^2/time^2", "<dv_x(r0) dv_x(r)>: covariance of v_x over the pairs", true));
    out.push_back(
        make_array("cvy", s1, cy, "length^2/time^2", "<dv_y(r0) dv_y(r)>: covariance of v_y over the pairs", true));
    out.push_back(make_array("cvx_norm", s1, nx, "", "cvx / <dv_x^2>(r0) (paper Fig. 2a)", true));
    out.push_back(make_array("cvy_norm", s1, ny, "", "cvy / <dv_y^2>(r0)", true));
    out.push_back(make_array("occupancy", s1, occ, "", "mean number of grains in the strip and bin per sample", true));
    out.push_back(make_array("velocity", s2, vel, "length/time",
                             "mean velocity (x, y) of the grains in the strip and bin", true));
    out.push_back(make_array("ref_variance", {2}, {var_x, var_y}, "length^2/time^2",
                             "<dv_x^2>, <dv_y^2> over the grains of the reference bin", true));
    out.push_back(
        make_int_array("samples", {}, {static_cast<std::int64_t>(std::llround(samples))}, "", "samples used"));
    out.push_back(make_scalar("origin_x", cfg_.x0, "length", "x0 of the reference point"));
    out.push_back(make_scalar("origin_y", cfg_.y0, "length", "y0: the strip's centre line"));
    out.push_back(make_scalar("width", scene().width, "length", "W, the scene's width (xi = (x - x0) / W)"));
    return out;
  }

 private:
  Correlation(const Scene& scene, const CorrelationConfig& c, int /*settled*/)
      : Estimator(kName, scene, c, correlation_layout(bins_of(scene, c)->count()), own_keys().list(c)),
        off_(correlation_offsets(bins_of(scene, c)->count())),
        cfg_(c),
        bins_(*bins_of(scene, c)) {
    periodic_ = scene.domain == DomainKind::kPeriodic;
    width_ = scene.width;
    height_ = scene.height;
  }
  double wrap_x(double d) const { return periodic_ ? d - width_ * std::round(d / width_) : d; }
  double wrap_y(double d) const { return periodic_ ? d - height_ * std::round(d / height_) : d; }

  Offsets off_;
  CorrelationConfig cfg_;
  Bins bins_;
  bool periodic_ = false;
  double width_ = 1.0, height_ = 1.0;
  std::optional<StripHistogram> strip_;  // one sample's sums per bin (scratch, made on first use)
};

}  // namespace

GRANULAR_REGISTER_ESTIMATOR(Correlation, "correlation",
                            "velocity correlation <dv(r0) dv(r)> across x from a point, against (x - x0)/W (Fig. 2a)")

std::unique_ptr<Estimator> make_correlation(const Scene& scene, const CorrelationConfig& config) {
  return std::make_unique<Correlation>(scene, config);
}

std::string validate(const Scene& scene, const CorrelationConfig& config) {
  return rule_violation(own_keys(), kName, scene, config);
}

}  // namespace granular::estimators
