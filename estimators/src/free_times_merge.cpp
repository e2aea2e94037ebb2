// free-times: merging two observations (docs/estimators.md "free-times",
// merging): the halves of one run, whose open flights are joined, or replicas.
#include <algorithm>
#include <bit>
#include <cmath>
#include <stdexcept>
#include <string>

#include "free_times.hpp"

namespace granular::estimators::free_times_detail {

void FreeTimes::merge_extra(const Estimator& other) {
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

bool FreeTimes::continues(const Extra& a, const Extra& b, std::uint64_t seed_a, std::uint64_t seed_b) const {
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

Extra FreeTimes::join(const Extra& a, const Extra& b) {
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

Extra FreeTimes::replica(Extra a, const Extra& b) const {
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

}  // namespace granular::estimators::free_times_detail
