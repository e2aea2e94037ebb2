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

namespace granular::estimators {
namespace {

using detail::flight_key;
using detail::RawEntry;
using detail::Sample;
using detail::stored_before;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr const char* kName = "free-times";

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

double arc_length(Vec2 v, const Gravity& gr, double S) {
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
Slot advanced(const Slot& s, const Gravity& gr, double t) {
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

// nb equal logarithmic bins spanning [lo, hi] exactly, nb = ceil(bpd log10(hi/lo)).
std::vector<double> log_edges(double lo, double hi, int bpd) {
  const double decades = std::log10(hi / lo);
  const int nb = std::max(1, static_cast<int>(std::ceil(bpd * decades - 1e-9)));
  std::vector<double> e(std::size_t(nb) + 1);
  for (int i = 0; i <= nb; ++i) e[std::size_t(i)] = lo * std::pow(hi / lo, double(i) / nb);
  e.front() = lo;
  e.back() = hi;
  return e;
}

// Window record offsets.
struct Offsets {
  int tau = 0, path = 0, chord = 0, outside = 0, completed = 0, tau_sum = 0, path_sum = 0, chord_sum = 0, censored = 0;
};

Layout make_layout(int nb_tau, int nb_path, Offsets& off) {
  Layout l;
  off.tau = l.add("tau_hist", Site::kWindow, nb_tau, "", "completed free flights per log bin of the free time");
  off.path = l.add("path_hist", Site::kWindow, nb_path, "", "completed free flights per log bin of the arc length");
  off.chord = l.add("chord_hist", Site::kWindow, nb_path, "", "completed free flights per log bin of the chord");
  off.outside = l.add("out_of_range", Site::kWindow, 6, "",
                      "completed flights below / above the range: time, time, arc, arc, chord, chord");
  off.completed = l.add("completed", Site::kWindow, 1, "", "completed free flights (in the region)");
  off.tau_sum = l.add("tau_total", Site::kWindow, 1, "time", "sum of the free times of completed flights");
  off.path_sum = l.add("path_total", Site::kWindow, 1, "length", "sum of the arc lengths of completed flights");
  off.chord_sum = l.add("chord_total", Site::kWindow, 1, "length", "sum of the chords of completed flights");
  off.censored = l.add("censored_escapes", Site::kWindow, 1, "", "flights ended by an escape (right-censored)");
  return l;
}

// A range "lo,hi" with 0 < lo < hi.
OptionKey<Config> range_key(std::string key, double Config::*lo, double Config::*hi, std::string unit) {
  const std::string rule = "must be two numbers lo,hi with 0 < lo < hi (" + unit + ")";
  return {std::move(key), OptionType::kFloatList,
          [lo, hi, rule](std::string_view est, const std::string& k, const std::string& text, Config& c) {
            const std::vector<double> r = parse_numbers(est, k, text);
            if (r.size() != 2) refuse_option(est, k, text, rule);
            c.*lo = r[0];
            c.*hi = r[1];
          },
          [lo, hi, rule](const Scene&, Config& c) { return c.*lo > 0.0 && c.*hi > c.*lo ? std::string() : rule; },
          [lo, hi](const Config& c) { return format_number(c.*lo) + "," + format_number(c.*hi); }};
}

// The keys of Config, each declared once.
const OptionKeys<Config>& own_keys() {
  static const OptionKeys<Config> keys({
      range_key("tau_range", &Config::tau_lo, &Config::tau_hi, "time"),
      range_key("path_range", &Config::path_lo, &Config::path_hi, "length"),
      [] {  // after the ranges: the rule across keys, at most 1e5 bins over them
        OptionKey<Config> k = integer_key<Config>("bins_per_decade", &Config::bins_per_decade, 1, 10000,
                                                  "must be an integer in [1, 10000]");
        k.settle = [](const Scene&, Config& c) -> std::string {
          if (c.bins_per_decade < 1 || c.bins_per_decade > 10000) return "must be an integer in [1, 10000]";
          const double bins =
              c.bins_per_decade * std::max(std::log10(c.tau_hi / c.tau_lo), std::log10(c.path_hi / c.path_lo));
          return bins > 1e5 ? "more than 1e5 bins over tau_range / path_range" : "";
        };
        return k;
      }(),
      integer_key<Config>("raw_cap", &Config::raw_cap, 0, 1000000000,
                          "must be an integer in [0, 1e9] (0: keep no raw values)"),
      OptionKey<Config>{"attribute", OptionType::kString,
                        [](std::string_view est, const std::string& k, const std::string& text, Config& c) {
                          if (text == "start") {
                            c.attribute_end = false;
                          } else if (text == "end") {
                            c.attribute_end = true;
                          } else {
                            refuse_option(est, k, text, "must be start or end");
                          }
                        },
                        nullptr, [](const Config& c) { return std::string(c.attribute_end ? "end" : "start"); }},
  });
  return keys;
}

Config parse(const Scene& scene, const Options& options) {
  if (auto it = options.find("raw_stride"); it != options.end()) {
    refuse_option(kName, "raw_stride", it->second,
                  "no longer an option: the raw values are a uniform sample of the whole run's flights, at most "
                  "raw_cap of them (docs/estimators.md, free-times)");
  }
  return own_keys().parse(kName, scene, options);  // FreeTimesConfig's default cells: 1,1
}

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
    const std::vector<RawEntry> kept = sample_of(x, open_all);
    return to_arrays(x, kept, open_all);
  }

  void load_extra_state(const std::vector<NamedArray>& a) override {
    Extra x;
    const auto f = [&](const char* n) -> const std::vector<double>& { return find_array(a, n).f64; };
    const auto i = [&](const char* n) -> const std::vector<std::int64_t>& { return find_array(a, n).i64; };
    const auto scalar_i = [&](const char* n) {
      const NamedArray& v = find_array(a, n);
      if (!v.integer || v.i64.size() != 1)
        throw std::invalid_argument(std::string(kName) + ": state: " + n + " must be an integer scalar");
      return v.i64[0];
    };
    const auto scalar_f = [&](const char* n) {
      const NamedArray& v = find_array(a, n);
      if (v.integer || v.f64.size() != 1)
        throw std::invalid_argument(std::string(kName) + ": state: " + n + " must be a scalar");
      return v.f64[0];
    };
    const auto expect = [&](const char* n, std::size_t size, bool integer) {
      const NamedArray& v = find_array(a, n);
      if (v.integer != integer || v.size() != size) {
        throw std::invalid_argument(std::string(kName) + ": state: " + n + " has " + std::to_string(v.size()) +
                                    " values, expected " + std::to_string(size));
      }
    };
    // Raw values: the sample's committed entries, then raw_open entries closed
    // at observed_until. A file without raw_key holds the first raw_cap
    // flights (older files), which cannot be merged as a sample.
    if (find_array_or_null(a, "raw_key") == nullptr) {
      throw std::invalid_argument(std::string(kName) +
                                  ": state: no raw_key array (written before the raw values were a whole-run sample; "
                                  "its raw values cannot be merged or continued)");
    }
    const std::size_t nr = find_array(a, "raw_time").size();
    for (const char* n : {"raw_path", "raw_chord"}) expect(n, nr, false);
    for (const char* n : {"raw_censored", "raw_grain", "raw_window", "raw_key"}) expect(n, nr, true);
    if (std::int64_t(nr) > cfg_.raw_cap) {
      throw std::invalid_argument(std::string(kName) + ": state: " + std::to_string(nr) +
                                  " raw entries, more than raw_cap = " + std::to_string(cfg_.raw_cap));
    }
    const std::int64_t open = scalar_i("raw_open");
    if (open < 0 || std::size_t(open) > nr)
      throw std::invalid_argument(std::string(kName) + ": state: raw_open out of range");
    const std::size_t committed = nr - std::size_t(open);
    for (std::size_t k = 0; k < committed; ++k) {
      const std::int64_t c = i("raw_censored")[k];
      if (c != 0 && c != 1) throw std::invalid_argument(std::string(kName) + ": state: raw_censored must be 0 or 1");
      RawEntry e;
      e.tau = f("raw_time")[k], e.path = f("raw_path")[k], e.chord = f("raw_chord")[k];
      e.key = std::bit_cast<std::uint64_t>(i("raw_key")[k]);
      e.life = i("raw_grain")[k], e.window = i("raw_window")[k];
      // Flight and window indices count events and windows of one run: far
      // below 2^53 (where they would stop being exact as doubles in the fits).
      constexpr std::int64_t kIndexLimit = std::int64_t{1} << 53;
      if (e.life < 0 || e.life >= kIndexLimit || e.window <= -kIndexLimit || e.window >= kIndexLimit) {
        throw std::invalid_argument(std::string(kName) + ": state: raw_grain[" + std::to_string(k) +
                                    "] = " + std::to_string(e.life) + " or raw_window = " + std::to_string(e.window) +
                                    " is out of range (0 <= raw_grain < 2^53, |raw_window| < 2^53)");
      }
      e.censored = std::int8_t(c);
      x.raw.v.push_back(e);
    }
    x.seen = scalar_i("raw_seen");
    x.lives = scalar_i("life_count");
    x.attach_base = scalar_i("attach_life_base");
    x.since = scalar_f("observed_from");
    x.until = scalar_f("observed_until");
    const std::size_t ns = find_array(a, "open_state").size();
    expect("open_life", ns, true);
    expect("open_start_time", ns, false);
    expect("open_arc", ns, false);
    expect("open_start_position", 2 * ns, false);
    expect("open_displacement", 2 * ns, false);
    expect("open_velocity", 2 * ns, false);
    x.slots.resize(ns);
    for (std::size_t k = 0; k < ns; ++k) {
      Slot& s = x.slots[k];
      s.state = i("open_state")[k];
      if (s.state < kNone || s.state > kAsleep)
        throw std::invalid_argument(std::string(kName) + ": state: open_state out of range");
      s.life = i("open_life")[k];
      s.t0 = f("open_start_time")[k];
      s.r0 = {f("open_start_position")[2 * k], f("open_start_position")[2 * k + 1]};
      s.arc = f("open_arc")[k];
      s.disp = {f("open_displacement")[2 * k], f("open_displacement")[2 * k + 1]};
      s.v = {f("open_velocity")[2 * k], f("open_velocity")[2 * k + 1]};
      s.tv = (s.state == kKnown || s.state == kPre) ? x.until : kNaN;  // stored brought to observed_until
    }
    const std::size_t no = find_array(a, "orphan_slot").size();
    for (const char* n : {"orphan_end_time", "orphan_first_time", "orphan_arc"}) expect(n, no, false);
    for (const char* n : {"orphan_end_position", "orphan_displacement", "orphan_first_velocity"})
      expect(n, 2 * no, false);
    expect("orphan_escape", no, true);
    for (std::size_t k = 0; k < no; ++k) {
      Orphan o;
      o.slot = i("orphan_slot")[k];
      if (o.slot < 0 || std::size_t(o.slot) >= ns)
        throw std::invalid_argument(std::string(kName) + ": state: orphan_slot out of range");
      o.t_end = f("orphan_end_time")[k];
      o.r_end = {f("orphan_end_position")[2 * k], f("orphan_end_position")[2 * k + 1]};
      o.first_t = f("orphan_first_time")[k];
      o.arc = f("orphan_arc")[k];
      o.disp = {f("orphan_displacement")[2 * k], f("orphan_displacement")[2 * k + 1]};
      o.v_first = {f("orphan_first_velocity")[2 * k], f("orphan_first_velocity")[2 * k + 1]};
      o.escape = i("orphan_escape")[k];
      x.orphans.push_back(o);
    }
    // The open flights of the per-grain table, offered to the committed
    // entries, must give back the stored sample: the same raw_open of them
    // kept, the same count left out.
    std::int64_t open_all = 0;
    const std::vector<RawEntry> kept = sample_of(x, open_all);
    std::int64_t reopened = 0;
    for (const RawEntry& e : kept) reopened += e.open;
    if (reopened != open || kept.size() != nr) {
      throw std::invalid_argument(std::string(kName) + ": state: raw_open = " + std::to_string(open) +
                                  " does not match the open flights of the per-grain table (" +
                                  std::to_string(reopened) + " of " + std::to_string(open_all) + " in the sample)");
    }
    if (scalar_i("raw_flights") != x.seen + open_all) {
      throw std::invalid_argument(std::string(kName) +
                                  ": state: raw_flights = " + std::to_string(scalar_i("raw_flights")) +
                                  " is not raw_seen + open flights = " + std::to_string(x.seen + open_all));
    }
    if (scalar_i("raw_dropped") != x.seen + open_all - std::int64_t(nr)) {
      throw std::invalid_argument(
          std::string(kName) + ": state: raw_dropped = " + std::to_string(scalar_i("raw_dropped")) +
          " is not raw_seen + open flights - raw entries = " + std::to_string(x.seen + open_all - std::int64_t(nr)));
    }
    x_ = std::move(x);
    seen_since_ = observing_since();
    loaded_ = true;
  }

  void merge_extra(const Estimator& other) override {
    const FreeTimes& o = dynamic_cast<const FreeTimes&>(other);
    Extra b = o.current();
    if (b.empty()) return;
    Extra a = current();
    if (a.empty()) {
      adopt(std::move(b));
      return;
    }
    if (continues(a, b, scene().seed, o.scene().seed)) {
      adopt(join(a, b));
    } else if (continues(b, a, o.scene().seed, scene().seed)) {
      adopt(join(b, a));
    } else {
      adopt(replica(std::move(a), b));
    }
  }

  void reset_extra() override {
    x_ = Extra{};
    loaded_ = false;
    const double t = now();
    seen_since_ = t;
    if (std::isfinite(t)) init_slots(std::size_t(std::max(scene().grains, 0)));
  }

 protected:
  std::vector<NamedArray> evaluate(const Totals& t) const override {
    const double* w = t.window();
    const double n = w[off_.completed];
    std::vector<NamedArray> out;
    const auto family = [&](const std::string& name, const std::vector<double>& e, int off, int out_lo,
                            const char* unit, const char* inv_unit, const std::string& what, bool edges) {
      const std::size_t nb = e.size() - 1;
      if (edges)
        out.push_back(make_array(name + "_edges", Shape({nb + 1}, {"edge"}), e, unit, "log bin edges of the " + what));
      std::vector<double> density(nb), survival(nb + 1);
      double above = w[off_.outside + out_lo + 1];
      survival[nb] = n > 0 ? above / n : kNaN;
      for (std::size_t b = nb; b-- > 0;) {
        const double c = w[off + int(b)];
        above += c;
        density[b] = n > 0 ? c / (n * (e[b + 1] - e[b])) : kNaN;
        survival[b] = n > 0 ? above / n : kNaN;
      }
      out.push_back(make_array(name + "_density", Shape({nb}, {"bin"}), std::move(density), inv_unit,
                               "probability density of the " + what + " (counts / (completed flights x bin width))",
                               true));
      out.push_back(make_array(
          name + "_survival", Shape({nb + 1}, {"edge"}), std::move(survival), "",
          "fraction of completed flights with " + what + " >= edge (1 at the bottom edge less the underflow)", true));
    };
    family("tau", tau_edges_, off_.tau, 0, "time", "1/time", "free time", true);
    family("path", path_edges_, off_.path, 2, "length", "1/length", "arc length", true);
    family("chord", path_edges_, off_.chord, 4, "length", "1/length", "chord (edges: path_edges)", false);
    out.push_back(make_int_array("flights", {}, {std::llround(n)}, "", "completed free flights in the region"));
    out.push_back(make_scalar("mean_free_time", n > 0 ? w[off_.tau_sum] / n : kNaN, "time",
                              "mean free time of completed flights", true));
    out.push_back(make_scalar("mean_free_path", n > 0 ? w[off_.path_sum] / n : kNaN, "length",
                              "mean arc length of completed flights", true));
    out.push_back(make_scalar("mean_chord", n > 0 ? w[off_.chord_sum] / n : kNaN, "length",
                              "mean chord of completed flights", true));
    std::vector<std::int64_t> under(3), over(3);
    for (int k = 0; k < 3; ++k) {
      under[std::size_t(k)] = std::llround(w[off_.outside + 2 * k]);
      over[std::size_t(k)] = std::llround(w[off_.outside + 2 * k + 1]);
    }
    out.push_back(make_int_array("underflow", Shape({3}, {"quantity"}, {"time", "arc", "chord"}), under, "",
                                 "completed flights below the range: time, arc, chord"));
    out.push_back(make_int_array("overflow", Shape({3}, {"quantity"}, {"time", "arc", "chord"}), over, "",
                                 "completed flights at or above the range: time, arc, chord"));
    out.push_back(make_int_array("censored", {}, {std::llround(w[off_.censored])}, "",
                                 "flights right-censored by an escape (open flights at the end: raw_open)"));
    return out;
  }

 private:
  FreeTimes(const Scene& scene, const Config& c, int /*settled*/)
      : Estimator(kName, scene, c, layout_for(c), own_keys().list(c)),
        cfg_(c),
        g_(scene.gravity),
        tau_edges_(log_edges(cfg_.tau_lo, cfg_.tau_hi, cfg_.bins_per_decade)),
        path_edges_(log_edges(cfg_.path_lo, cfg_.path_hi, cfg_.bins_per_decade)),
        tau_axis_(tau_edges_),
        path_axis_(path_edges_) {
    make_layout(int(tau_edges_.size()) - 1, int(path_edges_.size()) - 1, off_);  // the offsets of layout_for's fields
  }
  static Layout layout_for(const Config& c) {
    Offsets off;
    return make_layout(int(log_edges(c.tau_lo, c.tau_hi, c.bins_per_decade).size()) - 1,
                       int(log_edges(c.path_lo, c.path_hi, c.bins_per_decade).size()) - 1, off);
  }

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
  std::vector<RawEntry> sample_of(const Extra& x, std::int64_t& open_all) const {
    Sample sm = x.raw;
    const std::vector<RawEntry> open = open_flights(x);
    open_all = std::int64_t(open.size());
    for (const RawEntry& e : open) offer(e, sm);
    cut(sm);
    std::sort(sm.v.begin(), sm.v.end(), [](const RawEntry& a, const RawEntry& b) { return stored_before(a, b); });
    return std::move(sm.v);
  }

  std::vector<NamedArray> to_arrays(const Extra& x, const std::vector<RawEntry>& raw, std::int64_t open_all) const {
    const std::size_t nr = raw.size(), ns = x.slots.size(), no = x.orphans.size();
    std::vector<double> rt(nr), rp(nr), rc(nr);
    std::vector<std::int64_t> rcen(nr), rg(nr), rw(nr), rk(nr);
    std::int64_t open = 0;
    for (std::size_t k = 0; k < nr; ++k) {
      rt[k] = raw[k].tau, rp[k] = raw[k].path, rc[k] = raw[k].chord;
      rcen[k] = raw[k].censored, rg[k] = raw[k].life, rw[k] = raw[k].window;
      rk[k] = std::bit_cast<std::int64_t>(raw[k].key);
      open += raw[k].open;
    }
    const std::int64_t flights = x.seen + open_all, dropped = flights - std::int64_t(nr);
    std::vector<NamedArray> out;
    out.push_back(
        make_array("raw_time", {nr}, rt, "time", "free time of each kept flight (censored: time observed so far)"));
    out.push_back(make_array("raw_path", {nr}, rp, "length", "arc length of each kept flight"));
    out.push_back(make_array("raw_chord", {nr}, rc, "length", "chord |r_end - r_start| of each kept flight"));
    out.push_back(
        make_int_array("raw_censored", {nr}, rcen, "", "1: right-censored (escape, or still open at observed_until)"));
    out.push_back(make_int_array("raw_grain", {nr}, rg, "",
                                 "life id of the grain (unique per grain life; for group resampling)"));
    out.push_back(make_int_array("raw_window", {nr}, rw, "", "window of the flight's end"));
    out.push_back(make_int_array("raw_key", {nr}, rk, "",
                                 "sample key: 64-bit hash of the flight's start (bits as int64); the kept flights are "
                                 "those with the smallest keys (unsigned)"));
    out.push_back(
        make_int_array("raw_flights", {}, {flights}, "",
                       "flights offered to the sample: raw_seen + the open ones (the raw values are a uniform "
                       "sample of these)"));
    out.push_back(make_int_array("raw_dropped", {}, {dropped}, "", "flights not in the sample: raw_flights - entries"));
    out.push_back(
        make_int_array("raw_open", {}, {open}, "", "the last raw_open entries: flights open at observed_until"));
    out.push_back(make_int_array("raw_seen", {}, {x.seen}, "", "flights ended (completed or escaped) in the region"));
    out.push_back(make_int_array("life_count", {}, {x.lives}, "", "life ids handed out"));
    out.push_back(make_int_array("attach_life_base", {}, {x.attach_base}, "", "life id of slot 0 at attach / reset"));
    out.push_back(make_scalar("observed_from", x.since, "time", "attach or reset time (NaN: never attached)"));
    out.push_back(make_scalar("observed_until", x.until, "time", "time the open flights are closed at"));
    std::vector<std::int64_t> st(ns), life(ns);
    std::vector<double> t0(ns), arc(ns), r0(2 * ns), disp(2 * ns), vel(2 * ns);
    for (std::size_t k = 0; k < ns; ++k) {
      const Slot& s0 = x.slots[k];
      const bool moving = s0.state == kKnown || s0.state == kPre;
      const Slot s = moving ? advanced(s0, g_, x.until) : s0;
      st[k] = s.state, life[k] = s.life;
      t0[k] = moving ? s.t0 : kNaN;
      arc[k] = moving ? s.arc : kNaN;
      r0[2 * k] = s.state == kKnown ? s.r0.x : kNaN;
      r0[2 * k + 1] = s.state == kKnown ? s.r0.y : kNaN;
      disp[2 * k] = moving ? s.disp.x : kNaN;
      disp[2 * k + 1] = moving ? s.disp.y : kNaN;
      vel[2 * k] = moving ? s.v.x : kNaN;
      vel[2 * k + 1] = moving ? s.v.y : kNaN;
    }
    out.push_back(make_int_array("open_state", {ns}, st, "",
                                 "per grain slot: 0 nothing seen, 1 reflections only, 2 flight from a pair collision, "
                                 "3 injected, 4 escaped"));
    out.push_back(make_int_array("open_life", {ns}, life, "", "life id per grain slot"));
    out.push_back(
        make_array("open_start_time", {ns}, t0, "time", "start of the open flight (state 1: first event seen)"));
    out.push_back(make_array("open_start_position", {ns, 2}, r0, "length", "position at the start of the open flight"));
    out.push_back(make_array("open_arc", {ns}, arc, "length", "arc length of the open flight up to observed_until"));
    out.push_back(make_array("open_displacement", {ns, 2}, disp, "length",
                             "displacement of the open flight up to observed_until"));
    out.push_back(make_array("open_velocity", {ns, 2}, vel, "length/time", "velocity at observed_until"));
    std::vector<std::int64_t> os(no), oe(no);
    std::vector<double> ot(no), of(no), oa(no), orr(2 * no), od(2 * no), ov(2 * no);
    for (std::size_t k = 0; k < no; ++k) {
      const Orphan& o = x.orphans[k];
      os[k] = o.slot, oe[k] = o.escape;
      ot[k] = o.t_end, of[k] = o.first_t, oa[k] = o.arc;
      orr[2 * k] = o.r_end.x, orr[2 * k + 1] = o.r_end.y;
      od[2 * k] = o.disp.x, od[2 * k + 1] = o.disp.y;
      ov[2 * k] = o.v_first.x, ov[2 * k + 1] = o.v_first.y;
    }
    out.push_back(make_int_array("orphan_slot", {no}, os, "", "flights begun before observed_from: grain slot"));
    out.push_back(make_array("orphan_end_time", {no}, ot, "time", "their end (pair collision or escape)"));
    out.push_back(make_array("orphan_end_position", {no, 2}, orr, "length", "position at the ending pair collision"));
    out.push_back(make_array("orphan_first_time", {no}, of, "time", "first event of the slot seen"));
    out.push_back(make_array("orphan_arc", {no}, oa, "length", "arc length from the first event seen to the end"));
    out.push_back(
        make_array("orphan_displacement", {no, 2}, od, "length", "displacement from the first event seen to the end"));
    out.push_back(make_array("orphan_first_velocity", {no, 2}, ov, "length/time",
                             "velocity before the ending collision when it was the first event seen"));
    out.push_back(make_int_array("orphan_escape", {no}, oe, "", "1: ended by an escape"));
    return out;
  }

  // --- merging ---------------------------------------------------------------------

  // b continues a: attached where a ended, same seed and grains, and the
  // velocities at b's first collisions follow from a's table.
  bool continues(const Extra& a, const Extra& b, std::uint64_t seed_a, std::uint64_t seed_b) const {
    if (seed_a != seed_b || !std::isfinite(a.until) || !(a.until == b.since)) return false;
    if (a.slots.size() != b.slots.size() || a.slots.empty()) return false;
    for (const Orphan& o : b.orphans) {
      const Slot& s = a.slots[std::size_t(o.slot)];
      if (!(s.state == kKnown || s.state == kPre) || std::isnan(o.v_first.x)) continue;
      const Vec2 v = advanced(s, g_, o.first_t).v;
      if (!(norm(v - o.v_first) <= 1e-6 * (1.0 + norm(o.v_first)))) return false;
    }
    return true;
  }

  // a followed by b (b.since == a.until): flights open in a at the cut are
  // completed by their ends in b (added to the sums here), or stay open.
  Extra join(const Extra& a, const Extra& b) {
    Sums& sums = own_sums();
    const std::int64_t n = std::int64_t(a.slots.size()), base = b.attach_base;
    const auto remap = [&](std::int64_t id) {
      if (id >= base && id < base + n) return a.slots[std::size_t(id - base)].life;
      if (id < base) return id + a.lives;
      return id - (base + n) + a.lives + base;
    };
    Extra j;
    j.since = a.since;
    j.until = b.until;
    j.lives = a.lives + b.lives - n;
    j.attach_base = a.attach_base;
    j.raw = a.raw;
    j.seen = a.seen + b.seen;
    j.orphans = a.orphans;
    // The sample is a set: the order in which its parts are offered does not matter.
    for (const Orphan& o : b.orphans) {
      const Slot& s = a.slots[std::size_t(o.slot)];
      const std::int64_t window = window_of(o.t_end, config().t0, config().window);
      if (s.state == kKnown) {
        Slot f = advanced(s, g_, o.first_t);
        f.arc += o.arc;
        f.disp += o.disp;
        if (o.escape) {
          censor(f, o.t_end, window, &sums, j.raw, j.seen);
        } else {
          complete(f, o.t_end, o.r_end, window, sums, j.raw, j.seen);
        }
      } else if (s.state == kPre || s.state == kNone) {
        Orphan m = o;
        if (s.state == kPre) {
          const Slot f = advanced(s, g_, o.first_t);
          m.first_t = f.t0;
          m.arc = f.arc + o.arc;
          m.disp = f.disp + o.disp;
          m.v_first = {kNaN, kNaN};
        }
        j.orphans.push_back(m);
      }
    }
    for (RawEntry e : b.raw.v) {
      e.life = remap(e.life);
      offer(e, j.raw);
    }
    j.slots.resize(std::size_t(n));
    for (std::size_t k = 0; k < std::size_t(n); ++k) {
      const Slot& sa = a.slots[k];
      const Slot& sb = b.slots[k];
      Slot& s = j.slots[k];
      if (sb.state == kNone) {
        s = sa;
      } else if (sb.state == kPre && (sa.state == kKnown || sa.state == kPre)) {
        s = advanced(sa, g_, sb.t0);
        s.arc += sb.arc;
        s.disp += sb.disp;
        s.tv = sb.tv;
        s.v = sb.v;
      } else if (sb.state == kPre && sa.state == kFresh) {
        s = sa;
      } else {
        s = sb;
        s.life = remap(sb.life);
      }
    }
    return j;
  }

  // Independent runs: the union of the samples (b's open flights censored at
  // b's end), life ids of b offset to stay distinct.
  Extra replica(Extra a, const Extra& b) const {
    std::int64_t b_open = 0;
    for (RawEntry e : sample_of(b, b_open)) {
      e.life += a.lives;
      e.open = 0;
      offer(e, a.raw);
    }
    a.seen += b.seen + b_open;
    a.lives += b.lives;
    return a;
  }

  Offsets off_;
  Config cfg_;
  Gravity g_;
  std::vector<double> tau_edges_, path_edges_;
  detail::LogAxis tau_axis_, path_axis_;  // the bins of the edges above (exact, no log per value)
  Extra x_;
  double seen_since_ = kNaN;  // the attach / reset time the table belongs to
  bool loaded_ = false;       // x_ came from a file or a merge (since / until stored)
};

}  // namespace

GRANULAR_REGISTER_ESTIMATOR(FreeTimes, "free-times",
                            "free times and free paths (arc, chord) between pair collisions: N(tau), densities, raw "
                            "values with censoring (paper's alpha)")

std::unique_ptr<Estimator> make_free_times(const Scene& scene, const FreeTimesConfig& config) {
  return std::make_unique<FreeTimes>(scene, config);
}

std::string validate(const Scene& scene, const FreeTimesConfig& config) {
  return rule_violation(own_keys(), kName, scene, config);
}

}  // namespace granular::estimators
