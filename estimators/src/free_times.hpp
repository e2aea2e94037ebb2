// The free-times estimator (private): its types and class, shared by
// free_times.cpp (options, construction, the per-event work), free_times_merge.cpp
// (merging two observations: the open flights joined, or replicas) and
// free_times_results.cpp (results, and the state arrays written and read).
//
// free-times: the distribution of the grains' free times (time between two
// consecutive pair collisions of one grain) and free paths (arc length and
// chord of the flight in between), the paper's N(tau) (Denniston & Li 1999:
// "the (unnormalized) probability that a grain survives a time tau without
// suffering a collision, measured near the center of the dense column").
// Definitions in docs/estimators.md ("free-times").
//
// A free flight of a grain runs from one of its pair collisions to the next.
// Wall and sieve reflections bend it without ending it: its arc length is the
// sum of the exact parabola arcs  int |v0 + g s| ds  between its velocity
// changes (closed form, arc_length() below); its chord is |r_end - r_start|
// (in a periodic box the image given by the integrated displacement: the
// minimum image for flights shorter than half the box). Flights that did not
// start at a pair collision seen by the estimator (the first after injection,
// attach or reset) are skipped. A grain escaping through the sieve ends its
// flight without a collision: the flight is right-censored at the escape.
//
// Attribution: a flight counts when its start point (attribute = start, the
// default) or its end point (attribute = end) lies inside the region; its
// window is the window of its end. Completed flights fill log-binned
// histograms per window (Site::kWindow sums, so every result has block
// error bars); censored flights never enter them.
//
// Raw values (extra state) are a uniform random sample of at most raw_cap of
// all the run's flights in the region: a bottom-k sample. Each flight gets a
// 64-bit key, a hash of where it began (start time and position bits, the
// same in any pass over the same trajectory); the raw_cap flights with the
// smallest keys are kept. Which flights are kept does not depend on the order
// they arrive in, so the sample of a union is the bottom raw_cap of the union
// of the samples. The flights still open are offered to the sample (as
// censored entries) whenever the state is read.
//
// Merging the two halves of one run (the second attached where the first
// ended, same seed) joins the flights open at the cut with their ends in the
// second half, so that the merge equals one pass; any other merge (replicas)
// takes the union, the other's open flights becoming censored at its end.
#pragma once

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <tuple>
#include <stdexcept>

#include "granular/estimators/configs.hpp"
#include "granular/estimators/estimator.hpp"
#include "granular/estimators/option_keys.hpp"
#include "log_axis.hpp"
#include "raw_sample.hpp"

namespace granular::estimators::free_times_detail {

using detail::flight_key;
using detail::RawEntries;
using detail::RawEntry;
using detail::Sample;
using detail::stored_before;

inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
inline constexpr const char* kName = "free-times";

// Gravity g with |g|^2 and |g| computed once per estimator (the values a
// per-flight norm2(g) and sqrt(norm2(g)) would give, bit for bit).
struct Gravity {
  explicit Gravity(Vec2 g_) : g(g_), a(norm2(g_)), root_a(std::sqrt(a)) {}
  Vec2 g;
  double a, root_a;
};

// int_0^S |v + g s| ds, the arc length of a parabolic flight, in closed form
// and without cancellation. With a = |g|^2, w = s + (v.g)/a and
// h = |v x g| / a:  |v + g s| = sqrt(a) sqrt(w^2 + h^2), whose primitive is
// sqrt(a)/2 (w R + h^2 asinh(w/h)), R = sqrt(w^2 + h^2). When w keeps its sign
// on [w0, w1] the differences w1 R1 - w0 R0 and asinh(w1/h) - asinh(w0/h) are
// rewritten as products (w1 - w0 = S):
//   w1 R1 - w0 R0 = S (w1 + w0)(w1^2 + w0^2 + h^2) / (w1 R1 + w0 R0),
//   asinh(w1/h) - asinh(w0/h) = asinh(S (w1 + w0) / (w1 R0 + w0 R1)).

inline double arc_length(Vec2 v, const Gravity& gr, double S) {
  if (!(S > 0.0)) return 0.0;
  const Vec2 g = gr.g;
  const double a = gr.a;
  if (a == 0.0) return norm(v) * S;
  const double w0 = dot(v, g) / a, w1 = w0 + S;
  const double h = std::abs(v.x * g.y - v.y * g.x) / a, h2 = h * h;
  const double R0 = std::sqrt(w0 * w0 + h2), R1 = std::sqrt(w1 * w1 + h2);
  double lin = 0.0, log_term = 0.0;
  if (w0 >= 0.0 || w1 <= 0.0) {
    lin = S * (w1 + w0) * (w1 * w1 + w0 * w0 + h2) / (w1 * R1 + w0 * R0);
    if (h2 > 0.0) log_term = h2 * std::asinh(S * (w1 + w0) / (w1 * R0 + w0 * R1));
  } else {  // the speed passes its minimum inside: both terms add
    lin = w1 * R1 - w0 * R0;
    if (h > 0.0) log_term = h2 * (std::asinh(w1 / h) - std::asinh(w0 / h));
  }
  return 0.5 * gr.root_a * (lin + log_term);
}

// What is known about a grain slot's current flight.
enum SlotState : std::int64_t {
  kNone = 0,    // nothing seen since attach / reset (the flight began before)
  kPre = 1,     // reflections seen since attach / reset, no pair collision yet (t0 = first event)
  kKnown = 2,   // the flight began at a pair collision at t0, r0
  kFresh = 3,   // injected, no pair collision yet (not a free flight)
  kDead = 4,    // escaped, not yet re-injected
  kAsleep = 5,  // at rest (Scene::rest): its flight ended, censored, when it fell asleep
};

struct Slot {
  std::int64_t state = kNone;
  std::int64_t life = 0;  // unique per grain life
  double t0 = kNaN;       // kKnown: start time; kPre: time of the first event seen
  Vec2 r0{kNaN, kNaN};    // kKnown: position at the start (engine's)
  double tv = kNaN;       // last velocity change (kKnown, kPre)
  Vec2 v{kNaN, kNaN};     // velocity after it
  double arc = 0.0;       // arc length from t0 to tv
  Vec2 disp;              // displacement from t0 to tv
};

// The slot brought to time t (free flight under gravity g from tv).
inline Slot advanced(const Slot& s, const Gravity& gr, double t) {
  Slot a = s;
  const double S = t - s.tv;
  if (!(S > 0.0)) return a;
  const Vec2 g = gr.g;
  a.arc += arc_length(s.v, gr, S);
  a.disp += s.v * S + g * (0.5 * S * S);
  a.v = s.v + g * S;
  a.tv = t;
  return a;
}

// The end of a flight that began before attach / reset: joined with the other
// half of a run by merge().
struct Orphan {
  std::int64_t slot = 0;
  double t_end = 0;
  Vec2 r_end{kNaN, kNaN};  // pair collisions: the engine's position
  double first_t = 0;      // the first event of the slot since attach / reset
  double arc = 0;          // from first_t to t_end
  Vec2 disp;
  Vec2 v_first{kNaN, kNaN};  // velocity before the first event when it was this pair collision
  std::int64_t escape = 0;
};

struct Extra {
  std::vector<Slot> slots;
  Sample raw;  // the sample of committed entries
  std::vector<Orphan> orphans;
  std::int64_t seen = 0;         // committed flights offered to the sample (completed and escaped)
  std::int64_t lives = 0;        // life ids handed out
  std::int64_t attach_base = 0;  // life id of slot 0 at attach / reset
  double since = kNaN, until = kNaN;
  bool empty() const { return slots.empty() && raw.v.empty() && orphans.empty() && seen == 0; }
};

using Config = FreeTimesConfig;

// Window record offsets.
struct Offsets {
  int tau = 0, path = 0, chord = 0, outside = 0, completed = 0, tau_sum = 0, path_sum = 0, chord_sum = 0, censored = 0;
};

// Defined in free_times.cpp.
Layout make_layout(int nb_tau, int nb_path, Offsets& off);
const OptionKeys<Config>& own_keys();
Config parse(const Scene& scene, const Options& options);

class FreeTimes final : public Estimator {
 public:
  FreeTimes(const Scene& scene, const Options& options) : FreeTimes(scene, parse(scene, options), 0) {}
  FreeTimes(const Scene& scene, const Config& config)
      : FreeTimes(scene, settled(own_keys(), kName, scene, config), 0) {}

  std::uint32_t needs() const override { return kNeedPairs | kNeedPoints; }

  void prefetch(std::uint32_t i, std::uint32_t j) const override {
    if (i >= x_.slots.size() || j >= x_.slots.size()) return;
    for (const Slot* s : {&x_.slots[i], &x_.slots[j]}) {  // every cache line of the two slots
      const auto a = reinterpret_cast<std::uintptr_t>(s);
      for (std::uintptr_t l = a & ~std::uintptr_t{63}; l < a + sizeof(Slot); l += 64) {
        __builtin_prefetch(reinterpret_cast<const void*>(l), 1);
      }
    }
  }

  void on_branch(const Branch& b, Sums& out) override {
    check_attach();
    const PairCollision& e = *b.event;
    pair_end(e.i, e.time, e.r1, e.v1_before, e.v1_after, b.window, out);
    // A hit on a resting grain (its velocity 0 before and after, exactly: an
    // impulse between moving grains never leaves one at exactly 0) ends only
    // the mover's flight; the resting grain has none.
    const bool resting = e.v2_before.x == 0.0 && e.v2_before.y == 0.0 && e.v2_after.x == 0.0 && e.v2_after.y == 0.0;
    if (!resting) pair_end(e.j, e.time, e.r2, e.v2_before, e.v2_after, b.window, out);
  }

  // Only the engine's own values are used (time, id, v_after; the injection's
  // position), never the tracked position or velocity before: the result is
  // then the same bits whether or not another estimator makes the kinematics
  // layer track grains.
  void on_point(const PointEvent& p, Sums& out) override {
    check_attach();
    Slot& s = slot(p.id);
    switch (p.kind) {
      case PointKind::kWall:
      case PointKind::kSieveReflection:
        if (s.state == kKnown || s.state == kPre) {
          s = advanced(s, g_, p.time);
          s.v = p.v_after;
        } else if (s.state == kNone) {
          s.state = kPre;
          s.t0 = s.tv = p.time;
          s.v = p.v_after;
          s.arc = 0.0;
          s.disp = {};
        }
        break;
      case PointKind::kEscape:
      case PointKind::kSleep:  // the flight ends censored, as at an escape
        if (s.state == kKnown) {
          const Slot a = advanced(s, g_, p.time);
          censor(a, p.time, p.window, &out, x_.raw, x_.seen);
        } else if (s.state == kNone || s.state == kPre) {
          Orphan o;
          o.slot = p.id;
          o.t_end = p.time;
          o.escape = 1;
          if (s.state == kPre) {
            const Slot a = advanced(s, g_, p.time);
            o.first_t = a.t0;
            o.arc = a.arc;
            o.disp = a.disp;
          } else {
            o.first_t = p.time;
          }
          x_.orphans.push_back(o);
        }
        s.state = p.kind == PointKind::kSleep ? kAsleep : kDead;
        break;
      case PointKind::kWake: {  // from rest: like an injection, not a free flight until its first collision
        const std::int64_t life = s.life;
        s = Slot{};
        s.state = kFresh;
        s.life = life;
        break;
      }
      case PointKind::kInjection:
        s = Slot{};
        s.state = kFresh;
        s.life = x_.lives++;
        break;
    }
  }

  std::vector<NamedArray> extra_state() const override {
    const Extra x = current();
    std::int64_t open_all = 0;
    const RawEntries kept = sample_of(x, open_all);
    return to_arrays(x, kept, open_all);
  }

  void load_extra_state(const std::vector<NamedArray>& a) override;  // free_times_results.cpp

  void merge_extra(const Estimator& other) override;  // free_times_merge.cpp, with continues, join, replica

  void reset_extra() override {
    x_ = Extra{};
    loaded_ = false;
    const double t = now();
    seen_since_ = t;
    if (std::isfinite(t)) init_slots(std::size_t(std::max(scene().grains, 0)));
  }

 protected:
  std::vector<NamedArray> evaluate(const Totals& t) const override;  // free_times_results.cpp

 private:
  FreeTimes(const Scene& scene, const Config& c, int /*settled*/);  // free_times.cpp, with layout_for
  static Layout layout_for(const Config& c);

  // --- the per-grain table -----------------------------------------------------

  void init_slots(std::size_t n) {
    x_.slots.assign(n, Slot{});
    x_.attach_base = x_.lives;
    for (std::size_t k = 0; k < n; ++k) x_.slots[k].life = x_.lives + std::int64_t(k);
    x_.lives += std::int64_t(n);
  }

  // A new attach (or the first event after it): what happened between is not
  // known, so every slot starts over (flights open then are dropped).
  void check_attach() {
    const double s = observing_since();
    if (s == seen_since_ && !x_.slots.empty()) return;
    if (!(s == seen_since_) || loaded_) {
      x_.orphans.clear();
      x_.since = x_.until = kNaN;
      loaded_ = false;
    }
    seen_since_ = s;
    init_slots(std::size_t(std::max(scene().grains, 0)));
  }

  Slot& slot(std::uint32_t id) {
    if (id >= x_.slots.size()) {
      const std::size_t old = x_.slots.size();
      x_.slots.resize(std::size_t(id) + 1);
      for (std::size_t k = old; k < x_.slots.size(); ++k) x_.slots[k].life = x_.lives++;
    }
    return x_.slots[id];
  }

  Vec2 wrap(Vec2 r) const {
    const Grid& gr = grid();
    if (gr.periodic_x) r.x -= (gr.x1 - gr.x0) * std::floor((r.x - gr.x0) / (gr.x1 - gr.x0));
    if (gr.periodic_y) r.y -= (gr.y1 - gr.y0) * std::floor((r.y - gr.y0) / (gr.y1 - gr.y0));
    return r;
  }
  bool inside(Vec2 r) const {
    const Grid& gr = grid();
    if (gr.periodic_x && gr.periodic_y) return true;  // the region is the whole box
    r = wrap(r);
    return r.x >= gr.x0 && r.x <= gr.x1 && r.y >= gr.y0 && r.y <= gr.y1;
  }
  // |d| for d = r_end - r_start, with the periodic image closest to the
  // integrated displacement `disp`.
  double chord_of(Vec2 d, Vec2 disp) const {
    const Grid& gr = grid();
    if (gr.periodic_x) {
      const double L = gr.x1 - gr.x0;
      d.x += L * std::round((disp.x - d.x) / L);
    }
    if (gr.periodic_y) {
      const double L = gr.y1 - gr.y0;
      d.y += L * std::round((disp.y - d.y) / L);
    }
    return norm(d);
  }

  void record(const RawEntry& e, Sample& raw, std::int64_t& seen) const {
    ++seen;
    offer(e, raw);
  }
  void offer(const RawEntry& e, Sample& sm) const { sm.offer(e, std::size_t(cfg_.raw_cap)); }
  void cut(Sample& sm) const { sm.cut(std::size_t(cfg_.raw_cap)); }

  void fill(Sums& out, std::int64_t window, double tau, double path, double chord) const {
    double* w = out.window(window);
    const auto put = [&](const detail::LogAxis& ax, int off, int out_lo, double x) {
      const int b = ax.index(x);
      if (b < 0) {
        w[off_.outside + out_lo] += 1.0;
      } else if (b >= ax.size()) {
        w[off_.outside + out_lo + 1] += 1.0;
      } else {
        w[off + b] += 1.0;
      }
    };
    put(tau_axis_, off_.tau, 0, tau);
    put(path_axis_, off_.path, 2, path);
    put(path_axis_, off_.chord, 4, chord);
    w[off_.completed] += 1.0;
    w[off_.tau_sum] += tau;
    w[off_.path_sum] += path;
    w[off_.chord_sum] += chord;
  }

  // A completed flight (start r0 at t0, end r at t).
  void complete(const Slot& a, double t, Vec2 r, std::int64_t window, Sums& out, Sample& raw,
                std::int64_t& seen) const {
    if (!inside(cfg_.attribute_end ? r : a.r0)) return;
    const double tau = t - a.t0, chord = chord_of(r - a.r0, a.disp);
    fill(out, window, tau, a.arc, chord);
    record(entry(a, tau, chord, window, 0), raw, seen);
  }

  static RawEntry entry(const Slot& a, double tau, double chord, std::int64_t window, std::int8_t censored) {
    RawEntry e;
    e.tau = tau, e.path = a.arc, e.chord = chord;
    e.key = flight_key(a.t0, a.r0);
    e.life = a.life, e.window = window;
    e.censored = censored;
    return e;
  }

  // A flight right-censored at t by an escape (a = the slot brought to t),
  // counted in the sums.
  void censor(const Slot& a, double t, std::int64_t window, Sums* out, Sample& raw, std::int64_t& seen) const {
    if (!inside(cfg_.attribute_end ? a.r0 + a.disp : a.r0)) return;
    out->window(window)[off_.censored] += 1.0;
    record(entry(a, t - a.t0, norm(a.disp), window, 1), raw, seen);
  }

  void pair_end(std::uint32_t id, double t, Vec2 r, Vec2 vb, Vec2 va, std::int64_t window, Sums& out) {
    Slot& s = slot(id);
    if (s.state == kKnown) {
      complete(advanced(s, g_, t), t, r, window, out, x_.raw, x_.seen);
    } else if (s.state == kNone || s.state == kPre) {
      Orphan o;
      o.slot = id;
      o.t_end = t;
      o.r_end = r;
      if (s.state == kPre) {
        const Slot a = advanced(s, g_, t);
        o.first_t = a.t0;
        o.arc = a.arc;
        o.disp = a.disp;
      } else {
        o.first_t = t;
        o.v_first = vb;
      }
      x_.orphans.push_back(o);
    }
    const std::int64_t life = s.life;
    s = Slot{};
    s.state = kKnown;
    s.life = life;
    s.t0 = s.tv = t;
    s.r0 = r;
    s.v = va;
  }

  // --- extra state as a value ----------------------------------------------------

  double end_time() const {
    const double t = now();
    if (std::isnan(t)) return x_.until;
    return std::isnan(x_.until) ? t : std::max(t, x_.until);
  }

  // The extra state with since / until resolved (attached or not).
  Extra current() const {
    Extra x = x_;
    if (std::isnan(x.since)) x.since = observing_since();
    x.until = end_time();
    return x;
  }

  void adopt(Extra x) {
    x_ = std::move(x);
    loaded_ = true;
  }

  // The open flights (kKnown slots) in the region, closed at x.until as
  // censored entries (open = 1).
  std::vector<RawEntry> open_flights(const Extra& x) const {
    std::vector<RawEntry> out;
    if (x.slots.empty() || std::isnan(x.until)) return out;
    const std::int64_t window = window_of(x.until, config().t0, config().window);
    for (const Slot& s : x.slots) {
      if (s.state != kKnown) continue;
      const Slot a = advanced(s, g_, x.until);
      if (!inside(cfg_.attribute_end ? a.r0 + a.disp : a.r0)) continue;
      RawEntry e = entry(a, x.until - a.t0, norm(a.disp), window, 1);
      e.open = 1;
      out.push_back(e);
    }
    return out;
  }

  // The sample as read: the committed sample with the open flights offered,
  // in the stored order; open_all: the open flights in the region.
  RawEntries sample_of(const Extra& x, std::int64_t& open_all) const {
    Sample sm = x.raw;
    const std::vector<RawEntry> open = open_flights(x);
    open_all = std::int64_t(open.size());
    for (const RawEntry& e : open) offer(e, sm);
    cut(sm);
    std::sort(sm.v.begin(), sm.v.end(), [](const RawEntry& a, const RawEntry& b) { return stored_before(a, b); });
    return std::move(sm.v);
  }

  // The state arrays (free_times_results.cpp).
  std::vector<NamedArray> to_arrays(const Extra& x, const RawEntries& raw, std::int64_t open_all) const;

  // --- merging ---------------------------------------------------------------------

  // b continues a: attached where a ended, same seed and grains, and the
  // velocities at b's first collisions follow from a's table.
  bool continues(const Extra& a, const Extra& b, std::uint64_t seed_a, std::uint64_t seed_b) const;

  // a followed by b (b.since == a.until): flights open in a at the cut are
  // completed by their ends in b (added to the sums here), or stay open.
  Extra join(const Extra& a, const Extra& b);

  // Independent runs: the union of the samples (b's open flights censored at
  // b's end), life ids of b offset to stay distinct.
  Extra replica(Extra a, const Extra& b) const;

  Offsets off_;
  Config cfg_;
  Gravity g_;
  std::vector<double> tau_edges_, path_edges_;
  detail::LogAxis tau_axis_, path_axis_;  // the bins of the edges above (exact, no log per value)
  Extra x_;
  double seen_since_ = kNaN;  // the attach / reset time the table belongs to
  bool loaded_ = false;       // x_ came from a file or a merge (since / until stored)
};

}  // namespace granular::estimators::free_times_detail
