// free-times: the results (densities, survival, means) and the state arrays
// written and read (extra state: the raw sample, open flights, orphans).
#include <algorithm>
#include <bit>
#include <cmath>
#include <stdexcept>
#include <string>

#include "free_times.hpp"

namespace granular::estimators::free_times_detail {

void FreeTimes::load_extra_state(const std::vector<NamedArray>& a) {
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
  const RawEntries kept = sample_of(x, open_all);
  std::int64_t reopened = 0;
  for (const RawEntry& e : kept) reopened += e.open;
  if (reopened != open || kept.size() != nr) {
    throw std::invalid_argument(std::string(kName) + ": state: raw_open = " + std::to_string(open) +
                                " does not match the open flights of the per-grain table (" + std::to_string(reopened) +
                                " of " + std::to_string(open_all) + " in the sample)");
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

std::vector<NamedArray> FreeTimes::evaluate(const Totals& t) const {
  const double* w = t.window();
  const double n = w[off_.completed];
  std::vector<NamedArray> out;
  const auto family = [&](const std::string& name, const std::vector<double>& e, int off, int out_lo, const char* unit,
                          const char* inv_unit, const std::string& what, bool edges) {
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

std::vector<NamedArray> FreeTimes::to_arrays(const Extra& x, const RawEntries& raw, std::int64_t open_all) const {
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
  out.push_back(
      make_int_array("raw_grain", {nr}, rg, "", "life id of the grain (unique per grain life; for group resampling)"));
  out.push_back(make_int_array("raw_window", {nr}, rw, "", "window of the flight's end"));
  out.push_back(make_int_array("raw_key", {nr}, rk, "",
                               "sample key: 64-bit hash of the flight's start (bits as int64); the kept flights are "
                               "those with the smallest keys (unsigned)"));
  out.push_back(make_int_array("raw_flights", {}, {flights}, "",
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
  out.push_back(
      make_array("open_displacement", {ns, 2}, disp, "length", "displacement of the open flight up to observed_until"));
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

}  // namespace granular::estimators::free_times_detail
