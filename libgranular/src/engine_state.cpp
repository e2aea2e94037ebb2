// granular — the engine's state seam: Engine::capture_state and
// Engine::restore (granular/engine_state.hpp), the only way into the engine's
// private core from outside it.
#include <algorithm>
#include <cmath>
#include <cstring>
#include <unordered_map>
#include <memory>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "engine_core.hpp"
#include "granular/engine.hpp"

namespace granular {
namespace {

constexpr std::size_t kCounters = 10;  // Counters' integer fields stored in EngineState::counters

[[noreturn]] void fail(const std::string& where, const std::string& what) {
  throw std::runtime_error(where + ": " + what);
}

using detail::kInjectWait;
using detail::kParked;

// The grains' cells, read as row-major indices (checked below the grid's
// row-major count), in the engine's cell order (EngineCore::zorder).
void to_engine_cells(EngineCore& c) {
  for (auto& a : c.grains) a.cell = c.cell_from_rowmajor(a.cell);
}

// The restored state checked like a scene's initial state (engine.cpp), at the
// restored time: every value finite (pending event times may be +inf, never
// NaN), every grain that is not waiting for injection inside the domain with
// a radius in (0, d_max / 2], and no two grains overlapping beyond rounding
// (a relative 1e-9 of the contact distance: far above the rounding of an
// extrapolated position, far below any real overlap). Overlaps are found on a
// grid of its own (cells of one maximum diameter), so the check costs O(N)
// whatever the engine's cell structure.
void validate_restored(const EngineCore& c, const Scene& s, const std::string& where) {
  const std::size_t n = c.grains.size();
  const auto finite = [](double v) { return std::isfinite(v); };
  if (!finite(c.t_now) || !finite(c.t_offset) || !finite(c.sample_interval) || c.sample_interval < 0 ||
      std::isnan(c.next_sample)) {
    fail(where, "the clock (t_now, t_offset, sample_interval, next_sample) is not finite");
  }
  for (std::size_t i = 0; i < n; ++i) {
    const auto& a = c.grains[i];
    const auto& e = c.pending[i];
    if (!finite(a.x) || !finite(a.y) || !finite(a.vx) || !finite(a.vy) || !finite(a.t) || !finite(a.r) ||
        std::isnan(e.t_pair) || std::isnan(e.t_bound)) {
      fail(where, "grain " + std::to_string(i) +
                      " has a value that is not finite (position, velocity, time, radius or event time)");
    }
    if (!(a.r > 0) || a.r > 0.5 * s.d_max() * (1 + 1e-12)) {
      std::ostringstream os;
      os << "grain " << i << " has radius " << a.r << " outside (0, d_max / 2 = " << 0.5 * s.d_max() << "]";
      fail(where, os.str());
    }
  }
  // Ids a permutation; every grain listed once, in its own cell's list, and
  // every cell's list holding only its own grains (so no list holds a grain
  // of another cell, a waiting grain or a grain twice). Cells are reached
  // through the grains, so this costs O(N cell_cap) whatever the grid's size.
  std::vector<std::uint8_t> seen(n, 0);
  for (std::size_t i = 0; i < n; ++i) {
    if (seen[c.grain_id[i]]++)
      fail(where, "grain " + std::to_string(i) + " repeats the id " + std::to_string(c.grain_id[i]));
  }
  for (std::uint32_t i = 0; i < n; ++i) {
    const std::uint32_t cc = c.grains[i].cell;
    if (cc == kParked) continue;
    const std::uint32_t b = c.cells.find(cc);
    const std::uint32_t* m = c.cells.block_members(b);
    std::uint32_t listed = 0;
    for (std::uint32_t k = 0; k < c.cells.block_count(b); ++k) {
      const std::uint32_t j = m[k];
      if (j >= n || c.grains[j].cell != cc) {
        fail(where, "cell " + std::to_string(cc) + " lists grain " + std::to_string(j) +
                        " that is not its own or listed twice");
      }
      listed += j == i;
    }
    if (listed == 0) fail(where, "grain " + std::to_string(i) + " is in no cell's list");
    if (listed > 1) {
      fail(where,
           "cell " + std::to_string(cc) + " lists grain " + std::to_string(i) + " that is not its own or listed twice");
    }
  }
  std::vector<Vec2> pos(n);
  for (std::uint32_t i = 0; i < n; ++i) {
    Vec2 v;
    c.extrapolate(i, c.t_now, pos[i], v);
    if (!std::isfinite(pos[i].x) || !std::isfinite(pos[i].y) || !std::isfinite(v.x) || !std::isfinite(v.y)) {
      fail(where, "grain " + std::to_string(i) + " has a position or velocity that is not finite at the restored time");
    }
  }
  const double half = 0.5 * s.width;
  const bool per = s.domain == DomainKind::kPeriodic;
  const double cell = s.d_max();
  std::unordered_map<std::int64_t, std::vector<std::uint32_t>> grid;
  const auto key = [&](double x, double y) {
    const auto cx = static_cast<std::int64_t>(std::floor((x + half) / cell));
    const auto cy = static_cast<std::int64_t>(std::floor(y / cell));
    return std::make_pair(cx, cy);
  };
  const std::int64_t ncx = static_cast<std::int64_t>(std::ceil(s.width / cell)) + 1;
  for (std::uint32_t i = 0; i < n; ++i) {
    if (c.grains[i].cell == kParked) continue;  // waiting for injection: held outside the domain
    const Vec2 p = pos[i];
    const double r = c.grains[i].r;
    if (!per && (p.x < -half + r - 1e-9 || p.x > half - r + 1e-9 || p.y < r - 1e-9 || p.y > s.height - r + 1e-9)) {
      std::ostringstream os;
      os << "grain " << i << " at (" << p.x << ", " << p.y << ") with radius " << r << " lies outside the domain";
      fail(where, os.str());
    }
    if (per && (p.x < -half - 1e-9 || p.x > half + 1e-9 || p.y < -1e-9 || p.y > s.height + 1e-9)) {
      std::ostringstream os;
      os << "grain " << i << " at (" << p.x << ", " << p.y << ") lies outside the periodic box";
      fail(where, os.str());
    }
    const auto [cx, cy] = key(p.x, p.y);
    grid[cy * ncx + cx].push_back(i);
  }
  const std::int64_t ncy = static_cast<std::int64_t>(std::ceil(s.height / cell)) + 1;
  for (const auto& [k, members] : grid) {
    const std::int64_t cx = k % ncx, cy = k / ncx;
    for (std::int64_t oy = -1; oy <= 1; ++oy) {
      for (std::int64_t ox = -1; ox <= 1; ++ox) {
        std::int64_t xx = cx + ox, yy = cy + oy;
        if (per) {
          xx = (xx + ncx) % ncx;
          yy = (yy + ncy) % ncy;
        }
        const auto it = grid.find(yy * ncx + xx);
        if (it == grid.end()) continue;
        for (const std::uint32_t i : members) {
          for (const std::uint32_t j : it->second) {
            if (j <= i) continue;
            double dx = pos[j].x - pos[i].x, dy = pos[j].y - pos[i].y;
            if (per) {
              dx -= s.width * std::round(dx / s.width);
              dy -= s.height * std::round(dy / s.height);
            }
            const double sg = c.grains[i].r + c.grains[j].r;
            if (dx * dx + dy * dy < sg * sg * (1 - 2e-9)) {
              std::ostringstream os;
              os << "grains " << i << " and " << j << " overlap (distance " << std::sqrt(dx * dx + dy * dy) << " < "
                 << sg << ")";
              fail(where, os.str());
            }
          }
        }
      }
    }
  }
}

}  // namespace

using detail::kInjectWait;
using detail::kParked;

StateSizes state_sizes(const Scene& scene, std::size_t grains) {
  const GridShape gs = grid_shape(scene);  // the grid's shape only: nothing allocated
  StateSizes z;
  z.grains = grains;
  z.cells = gs.cells();
  z.cell_slots = gs.cells() * gs.cell_cap;
  return z;
}

std::size_t StateSizes::of(std::string_view name) const {
  if (name == "rng_state") return 4;
  if (name == "counters") return kCounters;
  if (name == "cell_n") return cells;       // legacy
  if (name == "cell_m") return cell_slots;  // legacy
  if (name == "rest_counts") return kRestCounts;
  if (name == "rest_energy") return kRestEnergies;
  return grains;
}

EngineState Engine::capture_state() const {
  const EngineCore& c = *core_;
  EngineState s;
  const std::size_t n = c.grains.size();
  s.grains = n;
  s.t_now = c.t_now;
  s.t_offset = c.t_offset;
  s.next_sync = c.next_sync;
  s.sample_interval = c.sample_interval;
  s.next_sample = c.next_sample;
  s.rng_state.assign(c.rng.state().begin(), c.rng.state().end());
  const Counters& k = c.counters;
  s.counters = {k.events,       k.collisions, k.wall_collisions, k.sieve_reflections, k.sieve_escapes, k.cell_crossings,
                k.stale_events, k.samples,    k.syncs,           k.elastic_by_model};
  s.energy_dissipated = k.energy_dissipated;
  s.energy_kept_by_model = k.energy_kept_by_model;
  s.dissipated_comp = c.dissipated_comp;
  s.kept_comp = c.kept_comp;
  s.injection_waits = k.injection_waits;
  s.stall_c0 = c.stall_c0;
  s.stall_t0 = c.stall_t0;
  s.stall_ref = c.stall_ref;
  s.stall_v0 = c.stall_v0;
  s.times_shifted = 1;
  s.impulse_rule = c.impulse_rule;
  for (auto* v : {&s.x, &s.y, &s.vx, &s.vy, &s.t, &s.radius, &s.t_pair, &s.t_bound}) v->resize(n);
  for (auto* v : {&s.cell, &s.ncoll, &s.partner, &s.partner_ncoll, &s.bound}) v->resize(n);
  // Record f holds the grain of rank f, partners are ranks and cells
  // row-major: the file the row-major engine writes, whatever the storage
  // order (EngineCore::rank).
  const std::vector<std::uint32_t> slot_of = c.by_rank();
  for (auto* v : {&s.id, &s.streak, &s.cell_slot}) v->assign(n, 0);
  for (auto* v : {&s.t_last, &s.streak_start}) v->assign(n, 0.0);
  if (c.scene.rest) s.rest_since.assign(n, 0.0);
  for (std::size_t f = 0; f < n; ++f) {
    const std::uint32_t i = slot_of[f];
    const auto& a = c.grains[i];
    s.x[f] = a.x;
    s.y[f] = a.y;
    s.vx[f] = a.vx;
    s.vy[f] = a.vy;
    s.t[f] = a.t;
    s.radius[f] = a.r;
    s.cell[f] = c.cell_to_rowmajor(a.cell);
    s.ncoll[f] = a.ncoll;
    const auto& e = c.pending[i];
    s.t_pair[f] = e.t_pair;
    s.t_bound[f] = e.t_bound;
    s.partner[f] = c.rank[e.partner];
    s.partner_ncoll[f] = e.partner_ncoll;
    s.bound[f] = e.bound;
    s.id[f] = c.grain_id[i];
    s.t_last[f] = c.t_last[i];
    s.streak_start[f] = c.streak_start[i];
    s.streak[f] = c.streak[i];
    if (c.scene.rest) s.rest_since[f] = c.rest_since[i];
    if (a.cell == kParked) continue;
    const std::uint32_t* m = c.cells.block_members(c.cells.find(a.cell));
    std::uint32_t k = 0;
    while (m[k] != i) ++k;  // every grain not parked is in its cell's list
    s.cell_slot[f] = k;
  }
  if (c.scene.rest) {
    s.rest_counts = {k.rest_sleeps, k.rest_wakes, k.rest_bounces, k.rest_elastic, k.rest_kicks};
    s.rest_energy = {k.energy_removed_by_rest, k.energy_added_by_rest, k.energy_kept_by_rest, k.rest_load_impulse};
  }
  return s;
}

Engine Engine::restore(const Scene& s, EngineState st, const std::string& where) {
  std::unique_ptr<EngineCore> core = make_core(s);
  EngineCore& c = *core;
  c.scene = s;
  const std::size_t n = st.grains;
  const StateSizes z = state_sizes(s, n);
  const bool legacy = legacy_cells(st);
  if (legacy) {  // a state written before cell_slot: the dense lists
    for (const auto& [name, v] : {std::pair{"cell_n", &st.legacy_cell_n}, std::pair{"cell_m", &st.legacy_cell_m}}) {
      if (v->size() != z.of(name)) {
        std::ostringstream os;
        os << "dataset " << name << " has " << v->size() << " values, expected " << z.of(name);
        fail(where, os.str());
      }
    }
  }
  c.init_cells(n);
  visit_arrays(st, [&](const char* name, const auto& v) {
    if (legacy && optional_array(name)) return;
    if (rest_array(name) && v.empty()) return;  // no resting grains stored: every grain awake
    if (rest_array(name) && !s.rest) {
      fail(where, std::string("dataset ") + name + " holds resting grains but the scene has rest.enabled = false");
    }
    if (v.size() != z.of(name)) {
      std::ostringstream os;
      os << "dataset " << name << " has " << v.size() << " values, expected " << z.of(name);
      fail(where, os.str());
    }
  });
  if (st.impulse_rule != EngineCore::kImpulseUnitNormal && st.impulse_rule != EngineCore::kImpulseUnbiased) {
    fail(where, "impulse_rule = " + std::to_string(st.impulse_rule) +
                    " is not a rule of this version (0: unit normal, 1: unbiased); the state was written by a newer "
                    "version of granular");
  }
  c.impulse_rule = st.impulse_rule;
  // The state decides (a state patched to the other rule keeps it); the scene says what it decided.
  c.scene.impulse_rule =
      st.impulse_rule == EngineCore::kImpulseUnbiased ? ImpulseRule::kUnbiased : ImpulseRule::kUnitNormal;
  c.t_now = st.t_now;
  c.t_offset = st.t_offset;
  c.next_sync = st.next_sync;
  c.sample_interval = st.sample_interval;
  c.next_sample = st.next_sample;
  c.rng.set_state({st.rng_state[0], st.rng_state[1], st.rng_state[2], st.rng_state[3]});
  const auto& cnt = st.counters;
  Counters& k = c.counters;
  k.events = cnt[0];
  k.collisions = cnt[1];
  k.wall_collisions = cnt[2];
  k.sieve_reflections = cnt[3];
  k.sieve_escapes = cnt[4];
  k.cell_crossings = cnt[5];
  k.stale_events = cnt[6];
  k.samples = cnt[7];
  k.syncs = cnt[8];
  k.elastic_by_model = cnt[9];
  k.energy_dissipated = st.energy_dissipated;
  k.energy_kept_by_model = st.energy_kept_by_model;
  k.injection_waits = st.injection_waits;
  c.dissipated_comp = st.dissipated_comp;
  c.kept_comp = st.kept_comp;
  if (st.times_shifted == 0) {  // written before these times were shifted: absolute times
    for (double& t : st.t_last) t -= st.t_offset;
    for (double& t : st.streak_start) t -= st.t_offset;
  }
  c.grain_id.assign(st.id.begin(), st.id.end());
  c.t_last.assign(st.t_last.begin(), st.t_last.end());
  c.streak_start.assign(st.streak_start.begin(), st.streak_start.end());
  c.streak.assign(st.streak.begin(), st.streak.end());
  c.grains.resize(n);
  c.pending.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    auto& a = c.grains[i];
    a.x = st.x[i];
    a.y = st.y[i];
    a.vx = st.vx[i];
    a.vy = st.vy[i];
    a.t = st.t[i];
    a.r = st.radius[i];
    a.cell = st.cell[i];  // row-major; in the engine's cell order below (to_engine_cells)
    a.ncoll = st.ncoll[i];
    const bool parked = st.cell[i] == kParked && st.bound[i] == kInjectWait && s.has_injection();
    const bool asleep = st.bound[i] == detail::kAsleep;
    if ((st.cell[i] >= z.cells && !parked) || st.partner[i] >= n || st.bound[i] > detail::kAsleep ||
        (st.bound[i] == kInjectWait && !parked) || c.grain_id[i] >= n ||
        (asleep && (!s.rest || st.rest_since.empty()))) {
      fail(where, "grain " + std::to_string(i) + " has an out-of-range cell, partner or event kind");
    }
    if (asleep &&
        (st.vx[i] != 0.0 || st.vy[i] != 0.0 || st.t_pair[i] != detail::kInf || st.t_bound[i] != detail::kInf)) {
      fail(where, "grain " + std::to_string(i) + " rests (bound = asleep) but has a velocity or a pending event");
    }
    if (parked) ++c.waiting;
    auto& e = c.pending[i];
    e.t_pair = st.t_pair[i];
    e.t_bound = st.t_bound[i];
    e.partner = st.partner[i];
    e.partner_ncoll = st.partner_ncoll[i];
    e.bound = static_cast<std::uint8_t>(st.bound[i]);
  }
  if (legacy) {  // slots from the dense lists, which must agree with the grains' cells
    st.cell_slot.assign(n, kParked);
    for (std::size_t cc = 0; cc < z.cells; ++cc) {
      const std::uint32_t cnt_c = st.legacy_cell_n[cc];
      if (cnt_c > c.cell_cap) fail(where, "cell " + std::to_string(cc) + " lists more grains than a cell can hold");
      for (std::uint32_t m = 0; m < cnt_c; ++m) {
        const std::uint32_t j = st.legacy_cell_m[cc * c.cell_cap + m];
        if (j >= n || c.grains[j].cell != cc || st.cell_slot[j] != kParked) {
          fail(where, "cell " + std::to_string(cc) + " lists a grain out of range, of another cell or twice");
        }
        st.cell_slot[j] = m;
      }
    }
    for (std::size_t i = 0; i < n; ++i) {
      if (st.cell_slot[i] == kParked) {
        if (c.grains[i].cell != kParked) fail(where, "grain " + std::to_string(i) + " is missing from its cell's list");
        st.cell_slot[i] = 0;
      }
    }
  }
  to_engine_cells(c);
  // The cell lists, rebuilt in their stored order: grains sorted by (cell,
  // slot) must give each cell the slots 0, 1, 2, ... (at most cell_cap of them).
  {
    std::vector<std::uint32_t> order;
    order.reserve(n);
    for (std::uint32_t i = 0; i < n; ++i) {
      if (c.grains[i].cell != kParked) order.push_back(i);
    }
    std::sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) {
      return c.grains[a].cell != c.grains[b].cell ? c.grains[a].cell < c.grains[b].cell
                                                  : st.cell_slot[a] < st.cell_slot[b];
    });
    for (std::size_t k = 0; k < order.size(); ++k) {
      const std::uint32_t i = order[k];
      const std::uint32_t expect =
          k > 0 && c.grains[order[k - 1]].cell == c.grains[i].cell ? st.cell_slot[order[k - 1]] + 1 : 0;
      if (st.cell_slot[i] != expect || expect >= c.cell_cap) {
        fail(where, "grain " + std::to_string(i) + " has cell_slot " + std::to_string(st.cell_slot[i]) + " in cell " +
                        std::to_string(c.grains[i].cell) + ", expected " + std::to_string(expect) +
                        " (slots of a cell run 0, 1, ... below " + std::to_string(c.cell_cap) + ")");
      }
      c.cells.insert(c.grains[i].cell, i);
    }
  }
  // Resting grains: which rest is their bound; a state without the rest
  // arrays (or with rest off) has every grain awake.
  c.init_rest();
  if (s.rest && !st.rest_since.empty()) {
    c.rest_since.assign(st.rest_since.begin(), st.rest_since.end());
    for (std::size_t i = 0; i < n; ++i) {
      if (c.pending[i].bound == detail::kAsleep) {
        c.gravity_factor[i] = 0.0;
        ++c.sleeping;
      }
    }
    if (st.rest_counts.size() == kRestCounts) {
      k.rest_sleeps = st.rest_counts[0];
      k.rest_wakes = st.rest_counts[1];
      k.rest_bounces = st.rest_counts[2];
      k.rest_elastic = st.rest_counts[3];
      k.rest_kicks = st.rest_counts[4];
    }
    if (st.rest_energy.size() == kRestEnergies) {
      k.energy_removed_by_rest = st.rest_energy[0];
      k.energy_added_by_rest = st.rest_energy[1];
      k.energy_kept_by_rest = st.rest_energy[2];
      k.rest_load_impulse = st.rest_energy[3];
    }
  }
  validate_restored(c, s, where);
  c.init_rank();  // records in rank order
  c.apply_layout();
  c.rebuild_heap();
  c.reset_checks();
  if (st.times_shifted != 0) {  // the stall window was stored: continue it
    if (st.stall_c0 > c.counters.collisions ||
        (st.stall_v0 != EngineState::kStallV0Absent && st.stall_v0 > c.velocity_changes())) {
      fail(where, "the stall window starts after the counted collisions (stall_c0 = " + std::to_string(st.stall_c0) +
                      ", stall_v0 = " + std::to_string(st.stall_v0) + ")");
    }
    c.stall_c0 = st.stall_c0;
    c.stall_t0 = st.stall_t0;
    c.stall_ref = st.stall_ref;
    // Without stall_v0 (an older state) the window goes on from stall_c0 in
    // pair collisions and counts the other velocity changes from here.
    c.stall_v0 = st.stall_v0 != EngineState::kStallV0Absent
                     ? st.stall_v0
                     : st.stall_c0 + c.counters.wall_collisions + c.counters.sieve_reflections;
  }
  return Engine(std::move(core));
}

}  // namespace granular
