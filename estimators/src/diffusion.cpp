// diffusion: how far grains move sideways after passing a point of the column,
// single tracers and pairs that start as neighbours (paper Fig. 2c;
// definitions and rules in docs/estimators.md, "diffusion").
//
// From scheduled samples (every `sample_interval`, at the absolute times
// k * sample_interval; samples at other times are ignored, so a tool that
// samples more often for another estimator changes nothing here):
//   - tagging: a grain is tagged at the first sample at which it has crossed
//     the line y = y0 downwards since the previous sample (y_prev > y0 >= y)
//     and lies within |x - x0| <= tag_width / 2. Its position at that sample
//     is r(0) and the sample's time is t = 0 of its track. A grain needs two
//     samples in the same life (no escape or injection in between) to be
//     tagged; a tracer is not tagged again while it is followed;
//   - partner: the grain nearest to the tracer at the tag sample, if their
//     centres are within pair_distance (default 2.2: touching neighbours,
//     diameters are 2 +- 0.3); the pair is followed while both live;
//   - at every later sample, lag k = (sample index - tag index): the tracer's
//     displacement Delta r = r(t) - r(0) (unwrapped in periodic domains) and
//     the pair's separation, booked up to k = lag_max / sample_interval;
//   - a tracer's life ends when it escapes through the sieve (exit statistics:
//     |x_exit - x(0)|, lifetime) or at a re-injection of its id; in scenes
//     without escapes, after lag_max (the grain may then be tagged again).
// Everything a tracer contributes (every lag and its exit) is booked in the
// window of its tag sample, so the jackknife deletes whole tracer lives and the
// error bars include the correlation along each track; block averaging over
// windows handles tracers tagged close in time.
// Per sample, the tracers are filled into a Boost.Histogram over the lag
// (bins.hpp: LagAxis, LagSums cells); the tracers at lag L were all tagged at
// sample k - L, so each lag's cell is then added into that one window.
//
// The tracers being followed are transient state, not sums: they are not in
// state(), do not survive load_state(), and merge() adds the sums only.
// Merging replicas (independent runs) is therefore exact; merging the two
// halves of one run in time loses the part of the tracks that straddle the
// cut (the second half does not know the first half's tracers).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numbers>
#include <optional>
#include <vector>

#include "granular/estimators/configs.hpp"
#include "granular/estimators/estimator.hpp"
#include "granular/estimators/option_keys.hpp"

#include "bins.hpp"

namespace granular::estimators {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr const char* kName = "diffusion";

// The lags booked: lag_max / sample_interval + 1 (0 above 1e5).
int lags_of(const DiffusionConfig& c) {
  const double n = std::floor(c.lag_max / c.sample_interval * (1.0 + 1e-12)) + 1.0;
  return n <= 1e5 ? static_cast<int>(n) : 0;
}

// The keys of DiffusionConfig, each declared once.
const OptionKeys<DiffusionConfig>& own_keys() {
  using C = DiffusionConfig;
  static const OptionKeys<C> keys({
      point_key<C>("origin", &C::x0, &C::y0),
      number_key<C>("tag_width", &C::tag_width, positive, "must be > 0 (length)"),
      number_key<C>("sample_interval", &C::sample_interval, positive, "must be > 0 (time)"),
      [] {  // after sample_interval: the lag count needs it
        OptionKey<C> k = number_key<C>("lag_max", &C::lag_max, positive, "must be > 0 (time)");
        k.settle = [](const Scene&, C& c) -> std::string {
          if (!(c.lag_max > 0.0)) return "must be > 0 (time)";
          if (lags_of(c) > 0) return "";
          return "lag_max / sample_interval = " + format_number(std::floor(c.lag_max / c.sample_interval)) +
                 ": more than 1e5 lags";
        };
        return k;
      }(),
      number_key<C>("pair_distance", &C::pair_distance, non_negative, "must be >= 0 (length; 0: no pairs)"),
  });
  return keys;
}

// Per-lag fields in the window record, each `lags` long.
enum Lag : int {
  kCount = 0,    // tracers measured at the lag
  kAbsDx,        // sum |dx|
  kDx2,          // sum dx^2
  kDy,           // sum dy
  kPairCount,    // pairs measured
  kPairAbsDx,    // sum |x_i - x_j|
  kPairDist,     // sum |r_i - r_j|
  kPairChange,   // sum (|r_i - r_j| - |r_i - r_j|_0)
  kPairNearest,  // sum [partner is still the tracer's nearest grain]
  kLagFields
};
static_assert(kLagFields == detail::LagSums::kFields, "one LagSums field per per-lag array, in the same order");
// Exit record: count, sum |dx|, sum dx^2, sum lifetime.
enum Exit : int { kExitCount = 0, kExitAbsDx, kExitDx2, kExitLife, kExitFields };

struct Offsets {
  int samples = 0, lag[kLagFields] = {}, exit = 0;
};

Layout diffusion_layout(int nl, Offsets& off) {
  Layout l;
  off.samples = l.add("samples", Site::kWindow, 1, "", "samples used (times k * sample_interval)");
  const char* names[kLagFields] = {"lag_tracers",   "lag_abs_dx",      "lag_dx2",
                                   "lag_dy",        "lag_pairs",       "lag_pair_abs_dx",
                                   "lag_pair_dist", "lag_pair_change", "lag_pair_nearest"};
  const char* units[kLagFields] = {"", "length", "length^2", "length", "", "length", "length", "length", ""};
  const char* what[kLagFields] = {"per lag: tracers measured (booked in the window of the tag sample)",
                                  "per lag: sum over tracers of |x(t) - x(0)|",
                                  "per lag: sum over tracers of (x(t) - x(0))^2",
                                  "per lag: sum over tracers of y(t) - y(0)",
                                  "per lag: tracer-partner pairs measured",
                                  "per lag: sum over pairs of |x_i - x_j|",
                                  "per lag: sum over pairs of |r_i - r_j|",
                                  "per lag: sum over pairs of |r_i - r_j| - |r_i - r_j| at the tag",
                                  "per lag: pairs whose partner is still the tracer's nearest grain"};
  for (int f = 0; f < kLagFields; ++f) off.lag[f] = l.add(names[f], Site::kWindow, nl, units[f], what[f]);
  off.exit = l.add("exit_sums", Site::kWindow, kExitFields, "",
                   "tracers that escaped: count, sum |x_exit - x(0)| [length], sum (x_exit - x(0))^2 [length^2], "
                   "sum of the time from tag to escape [time]");
  return l;
}

Layout diffusion_layout(int nl) {
  Offsets off;
  return diffusion_layout(nl, off);
}
Offsets diffusion_offsets(int nl) {
  Offsets off;
  diffusion_layout(nl, off);
  return off;
}

class Diffusion final : public Estimator {
 public:
  Diffusion(const Scene& scene, const Options& options) : Diffusion(scene, own_keys().parse(kName, scene, options)) {}
  Diffusion(const Scene& scene, const DiffusionConfig& config)
      : Diffusion(scene, settled(own_keys(), kName, scene, config), 0) {}

  std::uint32_t needs() const override { return kNeedSamples | kNeedPoints; }
  double sample_interval() const override { return cfg_.sample_interval; }

  void on_point(const PointEvent& p, Sums& out) override {
    if (p.kind != PointKind::kEscape && p.kind != PointKind::kInjection) return;
    ensure(p.id + std::size_t(1));
    Memo& m = memo_[p.id];
    ++life_[p.id];
    const std::int32_t t = tracer_of_[p.id];
    if (t >= 0) {
      if (p.kind == PointKind::kEscape) {
        const Tracer& tr = tracers_[std::size_t(t)];
        // The escape position, unwrapped from the last sample (chute: no wrap).
        const double x = m.valid ? m.ux + step_x(p.r.x - m.x) : p.r.x;
        const double dx = x - tr.ux0;
        double* w = out.window(tr.window) + off_.exit;
        w[kExitCount] += 1.0;
        w[kExitAbsDx] += std::abs(dx);
        w[kExitDx2] += dx * dx;
        w[kExitLife] += p.time - tr.t0;
      }
      drop(std::size_t(t));
    }
    m.valid = false;
  }

  void on_state_sample(const Sample& s, std::int64_t window, Sums& out) override {
    const double r = s.time / cfg_.sample_interval;
    const double kr = std::round(r);
    if (!(std::abs(r - kr) <= 1e-6)) return;  // not one of this estimator's sample times
    const auto k = static_cast<std::int64_t>(kr);
    const std::size_t n = s.r.size();
    ensure(n);
    out.window(window)[off_.samples] += 1.0;
    // Advance every grain's unwrapped position; find the downward crossings.
    crossed_.clear();
    const double half_tag = 0.5 * cfg_.tag_width;
    for (std::size_t i = 0; i < n; ++i) {
      Memo& m = memo_[i];
      const Vec2 p = s.r[i];
      if (m.valid) {
        const double dy = step_y(p.y - m.y);
        const bool down = m.y > cfg_.y0 && m.y + dy <= cfg_.y0;
        m.ux += step_x(p.x - m.x);
        m.uy += dy;
        if (down && std::abs(step_x(p.x - cfg_.x0)) <= half_tag && tracer_of_[i] < 0) {
          crossed_.push_back(static_cast<std::uint32_t>(i));
        }
      } else {
        m.valid = true;
        m.ux = p.x;
        m.uy = p.y;
      }
      m.x = p.x;
      m.y = p.y;
    }
    // Book the tracers followed so far at their lag.
    begin_booking();
    const bool escapes = scene().has_injection();
    for (std::size_t t = 0; t < tracers_.size();) {
      Tracer& tr = tracers_[t];
      const std::int64_t lag = k - tr.k0;
      if (lag >= 0 && lag < lags_) book(tr, static_cast<int>(lag), s);
      if (!escapes && lag >= lags_ - 1) {
        drop(t);  // no escape will end it: the track is complete
        continue;
      }
      ++t;
    }
    // New tracers (lag 0).
    for (std::uint32_t i : crossed_) {
      Tracer tr;
      tr.id = i;
      tr.life = life_[i];
      tr.window = window;
      tr.k0 = k;
      tr.t0 = s.time;
      tr.ux0 = memo_[i].ux;
      tr.uy0 = memo_[i].uy;
      double best = std::numeric_limits<double>::infinity();
      const std::int64_t j = nearest(s, i, &best);
      if (j >= 0 && best <= cfg_.pair_distance) {
        tr.partner = j;
        tr.partner_life = life_[std::size_t(j)];
        tr.d0 = best;
      }
      tracer_of_[i] = static_cast<std::int32_t>(tracers_.size());
      tracers_.push_back(tr);
      book(tracers_.back(), 0, s);
    }
    end_booking(out);
  }

 protected:
  std::vector<NamedArray> evaluate(const Totals& t) const override {
    const int nl = lags_;
    const std::size_t L = std::size_t(nl);
    const double* w = t.window();
    const double* f[kLagFields];
    for (int q = 0; q < kLagFields; ++q) f[q] = w + off_.lag[q];
    std::vector<double> lag(L), abs_dx(L), dx2(L), dy(L), psx(L), pd(L), pch(L), pnn(L), ref(L);
    std::vector<std::int64_t> tracers(L), pairs(L);
    const auto ratio = [](double a, double b) { return b > 0.0 ? a / b : kNaN; };
    for (std::size_t k = 0; k < L; ++k) {
      lag[k] = double(k) * cfg_.sample_interval;
      tracers[k] = static_cast<std::int64_t>(std::llround(f[kCount][k]));
      pairs[k] = static_cast<std::int64_t>(std::llround(f[kPairCount][k]));
      abs_dx[k] = ratio(f[kAbsDx][k], f[kCount][k]);
      dx2[k] = ratio(f[kDx2][k], f[kCount][k]);
      dy[k] = ratio(f[kDy][k], f[kCount][k]);
      psx[k] = ratio(f[kPairAbsDx][k], f[kPairCount][k]);
      pd[k] = ratio(f[kPairDist][k], f[kPairCount][k]);
      pch[k] = ratio(f[kPairChange][k], f[kPairCount][k]);
      pnn[k] = ratio(f[kPairNearest][k], f[kPairCount][k]);
    }
    // The t^(1/2) reference: c sqrt(t) meeting mean_abs_dx at the last lag
    // still holding at least half the tracers of lag 1.
    std::size_t kref = 0;
    if (L > 1 && f[kCount][1] > 0.0) {
      for (std::size_t k = 1; k < L; ++k) {
        if (f[kCount][k] >= 0.5 * f[kCount][1]) kref = k;
      }
    }
    const double c = kref > 0 ? abs_dx[kref] / std::sqrt(lag[kref]) : kNaN;
    for (std::size_t k = 0; k < L; ++k) ref[k] = c * std::sqrt(lag[k]);
    const double* e = w + off_.exit;
    const double exit_abs = ratio(e[kExitAbsDx], e[kExitCount]);
    const double exit_rms = e[kExitCount] > 0.0 ? std::sqrt(e[kExitDx2] / e[kExitCount]) : kNaN;
    const double exit_life = ratio(e[kExitLife], e[kExitCount]);

    std::vector<NamedArray> out;
    const Shape s1({L}, {"lag"});
    out.push_back(make_array("lag", s1, lag, "time", "time since tagging, k * sample_interval"));
    out.push_back(make_int_array("tracers", s1, tracers, "", "tracers measured at each lag"));
    out.push_back(
        make_array("mean_abs_dx", s1, abs_dx, "length", "<|x(t) - x(0)|> over tracers (paper Fig. 2c, solid)", true));
    out.push_back(make_array("mean_dx2", s1, dx2, "length^2", "<(x(t) - x(0))^2> over tracers", true));
    out.push_back(make_array("mean_dy", s1, dy, "length", "<y(t) - y(0)> over tracers (the fall since tagging)", true));
    out.push_back(make_int_array("pairs", s1, pairs, "", "tracer-partner pairs measured at each lag"));
    out.push_back(make_array("pair_separation_x", s1, psx, "length",
                             "<|x_i - x_j|> over pairs that started as nearest neighbours", true));
    out.push_back(make_array("pair_distance", s1, pd, "length",
                             "<|r_i - r_j|> over pairs that started as nearest neighbours (paper Fig. 2c, dashed)",
                             true));
    out.push_back(make_array("pair_distance_change", s1, pch, "length",
                             "<|r_i - r_j| - |r_i - r_j| at the tag> over pairs", true));
    out.push_back(make_array("pair_still_nearest", s1, pnn, "",
                             "fraction of pairs whose partner is still the tracer's nearest grain", true));
    out.push_back(make_array("sqrt_reference", s1, ref, "length",
                             "c t^(1/2), c = mean_abs_dx / t^(1/2) at sqrt_reference_lag (paper Fig. 2c, dot-dashed)"));
    out.push_back(make_scalar(
        "sqrt_reference_lag", kref > 0 ? lag[kref] : kNaN, "time",
        "the last lag holding at least half the tracers of lag 1 (where sqrt_reference meets mean_abs_dx)"));
    out.push_back(make_scalar("exit_abs_dx", exit_abs, "length",
                              "<|x_exit - x(0)|> over tracers that escaped (the paper: of order 1 radius)", true));
    out.push_back(
        make_scalar("exit_rms_dx", exit_rms, "length", "sqrt(<(x_exit - x(0))^2>) over tracers that escaped", true));
    out.push_back(
        make_scalar("exit_lifetime", exit_life, "time", "<time from tag to escape> over tracers that escaped", true));
    out.push_back(make_int_array("exits", {}, {static_cast<std::int64_t>(std::llround(e[kExitCount]))}, "",
                                 "tracers that escaped through the sieve"));
    out.push_back(
        make_int_array("samples", {}, {static_cast<std::int64_t>(std::llround(w[off_.samples]))}, "", "samples used"));
    out.push_back(make_scalar("origin_x", cfg_.x0, "length", "x0 of the tagging point"));
    out.push_back(make_scalar("origin_y", cfg_.y0, "length", "y0 of the tagging line"));
    return out;
  }

  void reset_extra() override {
    tracers_.clear();
    std::fill(tracer_of_.begin(), tracer_of_.end(), -1);
    for (Memo& m : memo_) m.valid = false;
  }

 private:
  Diffusion(const Scene& scene, const DiffusionConfig& c, int /*settled*/)
      : Estimator(kName, scene, c, diffusion_layout(lags_of(c)), own_keys().list(c)),
        off_(diffusion_offsets(lags_of(c))),
        cfg_(c),
        lags_(lags_of(c)) {
    periodic_ = scene.domain == DomainKind::kPeriodic;
    width_ = scene.width;
    height_ = scene.height;
    ensure(std::size_t(std::max(scene.grains, 0)));
  }

  struct Memo {                 // a grain at the previous sample of its life
    double x = 0.0, y = 0.0;    // as sampled (in a periodic box: wrapped)
    double ux = 0.0, uy = 0.0;  // unwrapped
    bool valid = false;
  };
  struct Tracer {
    std::uint32_t id = 0;
    std::uint64_t life = 0;
    std::int64_t window = 0;  // window of the tag sample: every contribution is booked there
    std::int64_t k0 = 0;      // sample index of the tag
    double t0 = 0.0;          // [time] tag time
    double ux0 = 0.0, uy0 = 0.0;
    std::int64_t partner = -1;
    std::uint64_t partner_life = 0;
    double d0 = 0.0;  // [length] |r_i - r_j| at the tag
  };

  double step_x(double d) const { return periodic_ ? d - width_ * std::round(d / width_) : d; }
  double step_y(double d) const { return periodic_ ? d - height_ * std::round(d / height_) : d; }

  void ensure(std::size_t n) {
    if (memo_.size() >= n) return;
    memo_.resize(n);
    life_.resize(n, 0);
    tracer_of_.resize(n, -1);
  }

  void drop(std::size_t t) {
    tracer_of_[tracers_[t].id] = -1;
    if (t + 1 != tracers_.size()) {
      tracers_[t] = tracers_.back();
      tracer_of_[tracers_[t].id] = static_cast<std::int32_t>(t);
    }
    tracers_.pop_back();
  }

  // The grain nearest to grain i at sample s (-1 if none); *d = its distance.
  std::int64_t nearest(const Sample& s, std::uint32_t i, double* d) const {
    const Vec2 a = s.r[i];
    std::int64_t best = -1;
    double b2 = std::numeric_limits<double>::infinity();
    for (std::size_t j = 0; j < s.r.size(); ++j) {
      if (j == i) continue;
      const double dx = step_x(s.r[j].x - a.x), dy = step_y(s.r[j].y - a.y);
      const double d2 = dx * dx + dy * dy;
      if (d2 < b2) {
        b2 = d2;
        best = static_cast<std::int64_t>(j);
      }
    }
    *d = std::sqrt(b2);
    return best;
  }

  // The sample's lag histogram, emptied (only the lags the last sample used).
  void begin_booking() {
    if (!lag_hist_) {
      lag_hist_.emplace(boost::histogram::make_histogram_with(boost::histogram::dense_storage<detail::LagSums>(),
                                                              detail::LagAxis(0, lags_)));
      lag_window_.assign(std::size_t(lags_), 0);
    }
    for (int lag : lags_used_) lag_hist_->at(lag) = detail::LagSums{};
    lags_used_.clear();
  }

  // Fills tracer tr at its lag into the sample's histogram.
  void book(const Tracer& tr, int lag, const Sample& s) {
    detail::LagSums& cell = lag_hist_->at(lag);
    if (cell.s[std::size_t(kCount)] == 0.0) {  // the lag's first tracer in this sample
      lags_used_.push_back(lag);
      lag_window_[std::size_t(lag)] = tr.window;  // every tracer at this lag was tagged at sample k - lag
    }
    const Memo& m = memo_[tr.id];
    const double dx = m.ux - tr.ux0, dy = m.uy - tr.uy0;
    if (tr.partner < 0 || life_[std::size_t(tr.partner)] != tr.partner_life) {
      (*lag_hist_)(lag, boost::histogram::sample(dx, dy, false, 0.0, 0.0, 0.0, false));
      return;
    }
    const std::size_t j = std::size_t(tr.partner);
    const double px = step_x(s.r[j].x - s.r[tr.id].x), py = step_y(s.r[j].y - s.r[tr.id].y);
    const double d = std::sqrt(px * px + py * py);
    double dn = 0.0;
    const bool still_nearest = nearest(s, tr.id, &dn) == tr.partner;
    (*lag_hist_)(lag, boost::histogram::sample(dx, dy, true, px, d, tr.d0, still_nearest));
  }

  // Adds each used lag's cell into the window of its tag sample.
  void end_booking(Sums& out) const {
    for (int lag : lags_used_) {
      const detail::LagSums& cell = lag_hist_->at(lag);
      double* w = out.window(lag_window_[std::size_t(lag)]);
      for (int f = 0; f < kLagFields; ++f) w[off_.lag[f] + lag] += cell.s[std::size_t(f)];
    }
  }

  Offsets off_;
  DiffusionConfig cfg_;
  int lags_ = 0;
  bool periodic_ = false;
  double width_ = 1.0, height_ = 1.0;
  std::vector<Memo> memo_;
  std::vector<std::uint64_t> life_;
  std::vector<std::int32_t> tracer_of_;
  std::vector<Tracer> tracers_;
  std::vector<std::uint32_t> crossed_;
  std::optional<detail::LagHistogram> lag_hist_;  // one sample's tracers by lag (built at the first sample)
  std::vector<std::int64_t> lag_window_;          // per lag: the window of its tag sample, this sample
  std::vector<int> lags_used_;                    // the lags filled in this sample, in first-fill order
};

}  // namespace

GRANULAR_REGISTER_ESTIMATOR(Diffusion, "diffusion",
                            "tracers tagged passing a point: <|x(t) - x(0)|>, <dx^2>, neighbour pairs' separation, "
                            "exit displacement (Fig. 2c)")

std::unique_ptr<Estimator> make_diffusion(const Scene& scene, const DiffusionConfig& config) {
  return std::make_unique<Diffusion>(scene, config);
}

std::string validate(const Scene& scene, const DiffusionConfig& config) {
  return rule_violation(own_keys(), kName, scene, config);
}

}  // namespace granular::estimators
