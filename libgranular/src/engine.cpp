// granular — Engine: construction of the initial state, the cell grid, the
// observer lists, and the accessors. The event loop is in engine_impl.cpp.
#include "granular/engine.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>

#include "compress_detail.hpp"
#include "engine_core.hpp"
#include "granular/compress.hpp"

namespace granular {

using detail::kInf;

// ---------------------------------------------------------------------------
// EngineCore helpers

void EngineCore::extrapolate(std::uint32_t i, double T, Vec2& r, Vec2& v) const {
  const detail::Grain& a = grains[i];
  if (a.cell == detail::kParked) {  // waiting for injection: held at rest outside the domain
    r = {a.x, a.y};
    v = {0.0, 0.0};
    return;
  }
  if (is_asleep(i)) {  // resting: a fixed obstacle
    r = {a.x, a.y};
    v = {0.0, 0.0};
    return;
  }
  const double dt = T - a.t;
  const Vec2 gv = scene.gravity;
  r = {a.x + (a.vx + 0.5 * gv.x * dt) * dt, a.y + (a.vy + 0.5 * gv.y * dt) * dt};
  v = {a.vx + gv.x * dt, a.vy + gv.y * dt};
  if (scene.domain == DomainKind::kPeriodic) {
    const double W = scene.width, H = scene.height;
    r.x -= W * std::floor((r.x - x0) / W);
    r.y -= H * std::floor(r.y / H);
  }
}

Snapshot EngineCore::snapshot_at(double T) const {
  Snapshot s;
  const std::size_t n = grains.size();
  s.time = t_offset + T;
  s.collisions = counters.collisions;
  s.r.resize(n);
  s.v.resize(n);
  s.radius.resize(n);
  s.mass.assign(n, scene.mass);
  for (std::size_t i = 0; i < n; ++i) {
    const std::uint32_t id = grain_id[i];
    extrapolate(static_cast<std::uint32_t>(i), T, s.r[id], s.v[id]);
    s.radius[id] = grains[i].r;
  }
  if (!gravity_factor.empty()) {
    s.asleep.assign(n, 0);
    for (std::size_t i = 0; i < n; ++i) s.asleep[grain_id[i]] = is_asleep(static_cast<std::uint32_t>(i)) ? 1 : 0;
  }
  return s;
}

namespace {

// A stable counting sort (O(N + keys)) of the slots in `in` by key(i) in
// [0, keys]: within each key the slots keep their order in `in`.
template <typename Key>
std::vector<std::uint32_t> counting_sort(const std::vector<std::uint32_t>& in, std::size_t keys, Key key) {
  std::vector<std::uint32_t> start(keys + 2, 0);
  for (const std::uint32_t i : in) ++start[key(i) + 1];
  for (std::size_t c = 1; c < start.size(); ++c) start[c] += start[c - 1];
  std::vector<std::uint32_t> out(in.size());
  for (const std::uint32_t i : in) out[start[key(i)]++] = i;
  return out;
}

// The key of the engine's own cell order (row-major or Z), waiting grains
// (kParked) last.
auto cell_key(const EngineCore& c) {
  return [&c](std::uint32_t i) -> std::size_t {
    const std::uint32_t cell = c.grains[i].cell;
    return cell == detail::kParked ? c.cells.cells() : cell;
  };
}

}  // namespace

void EngineCore::reorder_spatially() {
  const std::size_t n = grains.size();
  // 1. The new ranks: a stable sort by row-major cell of the grains in their
  // old rank order (grains waiting for injection, cell kParked, last): the
  // slots the row-major engine gives them.
  const std::vector<std::uint32_t> old_by_rank = by_rank();
  std::vector<std::uint32_t> order(n);  // new rank -> old slot
  const std::size_t nrow = static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny);
  auto row_key = [&](std::uint32_t i) -> std::size_t {
    const std::uint32_t c = grains[i].cell;
    return c == detail::kParked ? nrow : cell_to_rowmajor(c);
  };
  if (!cells.sparse()) {
    order = counting_sort(old_by_rank, nrow, row_key);  // the order of the comparison sort below
  } else {
    order = old_by_rank;
    std::stable_sort(order.begin(), order.end(),
                     [&](std::uint32_t a, std::uint32_t b) { return row_key(a) < row_key(b); });
  }
  for (std::uint32_t k = 0; k < n; ++k) rank[order[k]] = k;
  // 2. The storage order: the rank order itself (row-major cells), or a
  // stable counting sort of it by the cells' Z-order index, so that within
  // a cell the slots still run in rank order.
  if (zorder) {
    order = counting_sort(order, cells.cells(), cell_key(*this));
  }
  permute_slots(order, false);
  // The cell lists in slot order, hence in rank order within each cell (the
  // row-major engine's member order).
  cells.clear();
  for (std::uint32_t k = 0; k < n; ++k) {
    const std::uint32_t c = grains[k].cell;
    if (c == detail::kParked) continue;  // waiting grains sort last and are in no cell
    cells.insert(c, k);
  }
}

void EngineCore::apply_layout() {
  if (!zorder) return;
  permute_slots(counting_sort(by_rank(), cells.cells(), cell_key(*this)), true);
}

void EngineCore::permute_slots(const std::vector<std::uint32_t>& order, bool remap_cells) {
  const std::size_t n = grains.size();
  std::vector<std::uint32_t> slot(n);  // old slot -> new slot
  for (std::uint32_t k = 0; k < n; ++k) slot[order[k]] = k;
  auto permute = [&](auto& v) {
    auto copy = v;
    for (std::size_t k = 0; k < n; ++k) v[k] = copy[order[k]];
  };
  permute(grains);
  permute(pending);
  permute(grain_id);
  permute(rank);
  permute(t_last);
  permute(streak_start);
  permute(streak);
  if (!gravity_factor.empty()) {
    permute(gravity_factor);
    permute(rest_since);
  }
  if (stall_ncoll0.size() == n) permute(stall_ncoll0);
  for (auto& e : pending) e.partner = slot[e.partner];
  if (remap_cells) cells.remap(slot);
}

GridShape grid_shape(const Scene& scene) {
  const double dmax = scene.d_max();
  GridShape z;
  z.nx = std::max(1, static_cast<int>(std::floor(scene.width / dmax)));
  z.ny = std::max(1, static_cast<int>(std::floor(scene.height / dmax)));
  z.cell_w = scene.width / z.nx;
  z.cell_h = scene.height / z.ny;
  // Capacity from an area bound: disks of radius >= r_min with centres in a
  // cell_w x cell_h rectangle lie inside (cell_w + 2 r_min)(cell_h + 2 r_min).
  const double rmin = 0.5 * scene.d_min();
  const double bound = (z.cell_w + 2 * rmin) * (z.cell_h + 2 * rmin) / (std::numbers::pi * rmin * rmin);
  z.cell_cap = static_cast<std::uint32_t>(std::ceil(bound)) + 2;
  return z;
}

void EngineCore::init_cells(std::size_t n_grains) {
  const GridShape z = grid_shape(scene);
  x0 = -0.5 * scene.width;
  nx = z.nx;
  ny = z.ny;
  cell_w = z.cell_w;
  cell_h = z.cell_h;
  cell_cap = z.cell_cap;
  std::size_t ncell = z.cells();
  // The Z order on large dense grids without resting grains (their scan,
  // rest_impl.hpp, breaks ties by slot); GRANULAR_CELL_ORDER=row|z forces one.
  const char* force = std::getenv("GRANULAR_CELL_ORDER");
  const std::string order = force != nullptr ? force : "";
  const std::size_t tx = (static_cast<std::size_t>(nx) + kTile - 1) / kTile;
  const std::size_t ty = (static_cast<std::size_t>(ny) + kTile - 1) / kTile;
  const std::size_t nz = tx * ty * kTile * kTile;
  zorder = !scene.rest && nz < detail::kParked && detail::CellLists::dense_for(nz, n_grains) &&
           (order == "z" || (order != "row" && ncell >= kZOrderMinCells));
  z_col.clear();
  z_row.clear();
  if (zorder) {
    tiles_x = static_cast<std::uint32_t>(tx);
    ncell = nz;
    for (std::uint32_t x = 0; x < static_cast<std::uint32_t>(nx); ++x) z_col.push_back(detail::z_cell(x, 0, tiles_x));
    for (std::uint32_t y = 0; y < static_cast<std::uint32_t>(ny); ++y) z_row.push_back(detail::z_cell(0, y, tiles_x));
  }
  if (ncell >= detail::kParked) {  // validate() refuses such scenes; kept for states built in code
    std::ostringstream os;
    os << scene.source << ": the cell grid (" << nx << " x " << ny << " cells) exceeds the engine's 32-bit cell index";
    throw SceneError(os.str());
  }
  try {
    cells.init(ncell, n_grains, cell_cap);
  } catch (const std::bad_alloc&) {
    std::ostringstream os;
    os << scene.source << ": the cell lists for " << n_grains << " grains (" << nx << " x " << ny
       << " cells of at most " << cell_cap << " grains) need "
       << static_cast<double>(detail::CellLists::bytes_for(ncell, n_grains, cell_cap)) / 1048576.0
       << " MiB, more than this process can allocate";
    throw SceneError(os.str());
  }
}

std::uint32_t EngineCore::cell_of(double x, double y) const {
  int cx = static_cast<int>(std::floor((x - x0) / cell_w));
  int cy = static_cast<int>(std::floor(y / cell_h));
  cx = std::clamp(cx, 0, nx - 1);
  cy = std::clamp(cy, 0, ny - 1);
  return cell_at(cx, cy);
}

void EngineCore::cell_insert(std::uint32_t i, std::uint32_t c) {
  if (!cells.insert(c, i)) {
    std::ostringstream os;
    os << "granular: cell " << c << " holds more than " << cell_cap
       << " grains: grains overlap (bad initial state or engine bug)";
    throw std::logic_error(os.str());
  }
  grains[i].cell = c;
}

void EngineCore::cell_remove(std::uint32_t i, std::uint32_t c) {
  if (!cells.remove(c, i)) throw std::logic_error("granular: grain missing from its cell (engine bug)");
}

const Counters& EngineCore::counters_out() const {
  counters_view = counters;
  counters_view.energy_dissipated += dissipated_comp;
  counters_view.energy_kept_by_model += kept_comp;
  if (sleeping > 0) {  // the static load of the grains resting now, up to now
    const double w = scene.mass * std::hypot(scene.gravity.x, scene.gravity.y);
    for (std::size_t i = 0; i < grains.size(); ++i) {
      if (is_asleep(static_cast<std::uint32_t>(i))) counters_view.rest_load_impulse += w * (t_now - rest_since[i]);
    }
  }
  return counters_view;
}

double EngineCore::inject_retry_delay() const {
  const double d = scene.d_max();
  const double v = std::max(std::hypot(scene.inject_velocity.x, scene.inject_velocity.y),
                            std::sqrt(std::hypot(scene.gravity.x, scene.gravity.y) * d));
  return v > 0 ? d / v : 1.0;
}

void EngineCore::reset_checks() {
  stall_c0 = counters.collisions;
  stall_v0 = velocity_changes();
  stall_t0 = t_now;
  stall_ref = 0;
  stall_ncoll0.resize(grains.size());
  for (std::size_t k = 0; k < grains.size(); ++k) stall_ncoll0[k] = grains[k].ncoll;
  quiet_collisions = counters.collisions;
  quiet_events = counters.events;
}

void EngineCore::rebuild_heap() {
  std::vector<double> keys(pending.size());
  for (std::size_t i = 0; i < pending.size(); ++i) keys[i] = std::min(pending[i].t_pair, pending[i].t_bound);
  heap.build(keys, rank.size() == keys.size() ? rank.data() : nullptr);
}

// ---------------------------------------------------------------------------
// Initial states

namespace {

std::string where(const Scene& s) { return s.source; }

double draw_radius(const Scene& s, detail::Rng& rng) {
  // validate() keeps delta_cut where at least 1 in 1000 draws is accepted;
  // the bound makes the loop end whatever the scene (a miss has probability
  // below e^-1000 there).
  constexpr int kMaxDraws = 1'000'000;
  for (int draw = 0; draw < kMaxDraws; ++draw) {
    const double delta = rng.normal();
    if (std::abs(delta) <= s.delta_cut) return 0.5 * (2.0 + s.eps_d * delta);
  }
  throw SceneError(s.source + ": grains.delta_cut = " + std::to_string(s.delta_cut) +
                   ": no diameter drawn within the cut in 1000000 draws");
}

// Triangular lattice, row by row from the bottom. In a periodic box the rows
// and columns are spread evenly so the lattice tiles the box (pitch
// init_spacing * d_max or more). With walls the pitch is init_spacing *
// max(d_max, 1.05 * mean diameter): with a size spread below 5% (eps_d = 0
// included) the sites are 5% further apart than the diameters, and the first
// column and row keep half that gap from the walls and floor, so no two
// grains and no grain and wall touch (a drawn diameter is below d_max
// whenever eps_d > 0).
std::vector<GrainState> lattice_state(const Scene& s) {
  const bool per = s.domain == DomainKind::kPeriodic;
  const double a = s.init_spacing * (per ? s.d_max() : std::max(s.d_max(), 1.05 * 2.0));
  const double rh = a * std::sqrt(3.0) / 2.0;
  std::vector<GrainState> out;
  const double half = 0.5 * s.width;
  if (per) {
    const int ncol = static_cast<int>(std::floor(s.width / a));
    int nrow = static_cast<int>(std::floor(s.height / rh));
    if (nrow % 2) --nrow;  // an even number of rows keeps the offsets periodic
    const double dx = s.width / ncol, dy = s.height / std::max(nrow, 1);
    for (int row = 0; row < nrow && out.size() < static_cast<std::size_t>(s.grains); ++row) {
      for (int col = 0; col < ncol && out.size() < static_cast<std::size_t>(s.grains); ++col) {
        out.push_back({{-half + (col + 0.25 + 0.5 * (row % 2)) * dx, (row + 0.5) * dy}, {}, 2.0});
      }
    }
  } else {
    // r: the half-pitch for a tight lattice, more when the pitch exceeds d_max.
    const double r = 0.5 * s.d_max() + 0.5 * (a / s.init_spacing - s.d_max());
    const int ncol = static_cast<int>(std::floor((s.width - 2 * r) / a)) + 1;
    for (int row = 0; out.size() < static_cast<std::size_t>(s.grains); ++row) {
      const double y = r + row * rh;
      if (y > s.height - r) break;
      const double off = (row % 2) ? 0.5 * a : 0.0;
      for (int col = 0; col < ncol && out.size() < static_cast<std::size_t>(s.grains); ++col) {
        const double x = -half + r + off + col * a;
        if (x > half - r) break;
        out.push_back({{x, y}, {}, 2.0});
      }
    }
  }
  if (out.size() < static_cast<std::size_t>(s.grains)) {
    std::ostringstream os;
    os << where(s) << ": grains.count = " << s.grains << ": only " << out.size()
       << " lattice sites fit in the domain with init.spacing = " << s.init_spacing;
    if (s.init_spacing > 1.0) {
      os << " (lower the spacing toward its minimum 1, lower the count, or enlarge the domain)";
    } else {
      os << " (the spacing is at its minimum 1: lower grains.count or eps_d, enlarge the domain, or use init.kind = "
            "\"file\")";
    }
    throw SceneError(os.str());
  }
  return out;
}

// Calls f(j) for every grain j in the 3 x 3 cells around cell cc (wrapped in
// periodic domains, clipped at the walls): the neighbour walk of the set-up
// checks (the engine's predictions have their own, in engine_impl.cpp).
template <class F>
void for_each_near(const EngineCore& c, std::uint32_t cc, F&& f) {
  const bool per = c.scene.domain == DomainKind::kPeriodic;
  const int cx = c.cell_x(cc), cy = c.cell_y(cc);
  for (int oy = -1; oy <= 1; ++oy) {
    for (int ox = -1; ox <= 1; ++ox) {
      int xx = cx + ox, yy = cy + oy;
      if (per) {
        xx = (xx + c.nx) % c.nx;
        yy = (yy + c.ny) % c.ny;
      } else if (xx < 0 || yy < 0 || xx >= c.nx || yy >= c.ny) {
        continue;
      }
      const std::uint32_t nb = c.cells.find(c.cell_at(xx, yy));
      for (std::uint32_t k = 0; k < c.cells.block_count(nb); ++k) f(c.cells.block_members(nb)[k]);
    }
  }
}

// Separation of grain j's centre from (x, y), minimum image in periodic domains.
Vec2 separation(const EngineCore& c, std::uint32_t j, double x, double y) {
  const Scene& s = c.scene;
  double dx = c.grains[j].x - x, dy = c.grains[j].y - y;
  if (s.domain == DomainKind::kPeriodic) {
    dx -= s.width * std::round(dx / s.width);
    dy -= s.height * std::round(dy / s.height);
  }
  return {dx, dy};
}

// Random sequential addition: places every grain (sizes drawn) at a uniform
// position below init.fill_height that overlaps no grain placed before it,
// 1000 tries each.
void place_randomly(EngineCore& c, std::vector<GrainState>& grains) {
  const Scene& s = c.scene;
  const std::size_t n = grains.size();
  const bool per = s.domain == DomainKind::kPeriodic;
  const double top = s.init_fill_height > 0 ? s.init_fill_height : s.height;
  c.grains.assign(0, {});
  c.grains.resize(n);
  c.init_cells();
  for (std::size_t i = 0; i < n; ++i) {
    const double r = 0.5 * grains[i].diameter;
    bool ok = false;
    for (int tries = 0; tries < 1000 && !ok; ++tries) {
      const double x = per ? c.x0 + c.rng.uniform() * s.width : c.x0 + r + c.rng.uniform() * (s.width - 2 * r);
      const double y = per ? c.rng.uniform() * top : r + c.rng.uniform() * (top - 2 * r);
      ok = true;
      const std::uint32_t cc = c.cell_of(x, y);
      for_each_near(c, cc, [&](std::uint32_t j) {
        const Vec2 d = separation(c, j, x, y);
        const double sg = r + c.grains[j].r;
        if (d.x * d.x + d.y * d.y < sg * sg) ok = false;
      });
      if (ok) {
        grains[i].r = {x, y};
        c.grains[i].x = x;
        c.grains[i].y = y;
        c.grains[i].r = r;
        c.cell_insert(static_cast<std::uint32_t>(i), cc);
      }
    }
    if (!ok) {
      std::ostringstream os;
      os << s.source << ": init.kind = \"random\": could not place grain " << i << " of " << n
         << " without overlap after 1000 tries (random addition jams near packing 0.5; use init.kind = \"lattice\")";
      throw SceneError(os.str());
    }
  }
}

// Maxwellian velocities at init.temperature, with the mean removed. The
// granular temperature is per unit mass, as the estimators define it:
// T = (<dvx^2> + <dvy^2>) / 2, so each component has variance T whatever the
// mass (docs/scenes.md).
void draw_velocities(EngineCore& c, std::vector<GrainState>& grains) {
  const double sd = std::sqrt(c.scene.init_temperature);
  Vec2 mean{};
  for (auto& gs : grains) {
    gs.v = {sd * c.rng.normal(), sd * c.rng.normal()};
    mean += gs.v;
  }
  if (grains.size() > 1) {
    mean *= 1.0 / static_cast<double>(grains.size());
    for (auto& gs : grains) gs.v -= mean;
  }
}

// Grain i's position, folded into a periodic box; refuses a diameter outside
// (0, d_max] or a walled grain outside the domain.
Vec2 checked_position(const Scene& s, std::size_t i, const GrainState& gs) {
  const double half = 0.5 * s.width;
  const double r = 0.5 * gs.diameter;
  if (!(gs.diameter > 0) || r > 0.5 * s.d_max() * (1 + 1e-12)) {
    std::ostringstream os;
    os << s.source << ": initial grain " << i << ": diameter " << gs.diameter << " outside (0, d_max = " << s.d_max()
       << "]";
    throw SceneError(os.str());
  }
  Vec2 p = gs.r;
  if (s.domain == DomainKind::kPeriodic) {
    p.x -= s.width * std::floor((p.x + half) / s.width);
    p.y -= s.height * std::floor(p.y / s.height);
  } else if (p.x < -half + r - 1e-9 || p.x > half - r + 1e-9 || p.y < r - 1e-9 || p.y > s.height - r + 1e-9) {
    std::ostringstream os;
    os << s.source << ": initial grain " << i << " at (" << p.x << ", " << p.y << ") with radius " << r
       << " lies outside the domain";
    throw SceneError(os.str());
  }
  return p;
}

// Fills grains (positions, radii, velocities) for the scene's init kind and
// loads them into the core.
void load_state(EngineCore& c, std::vector<GrainState> grains, bool draw_sizes) {
  const Scene& s = c.scene;
  const std::size_t n = grains.size();
  if (draw_sizes) {
    for (auto& gs : grains) gs.diameter = 2.0 * draw_radius(s, c.rng);
  }
  // Random sequential addition needs the sizes first, so it is done here.
  if (s.init == InitKind::kRandom && draw_sizes) place_randomly(c, grains);
  if (draw_sizes && s.init_temperature > 0) draw_velocities(c, grains);
  // Load into the engine's records and check the state is legal.
  c.grains.assign(n, {});
  c.init_cells();
  for (std::size_t i = 0; i < n; ++i) {
    const GrainState& gs = grains[i];
    const Vec2 p = checked_position(s, i, gs);
    auto& a = c.grains[i];
    a.x = p.x;
    a.y = p.y;
    a.vx = gs.v.x;
    a.vy = gs.v.y;
    a.r = 0.5 * gs.diameter;
    a.t = 0;
    c.cell_insert(static_cast<std::uint32_t>(i), c.cell_of(p.x, p.y));
  }
  c.pending.assign(n, {});
  c.grain_id.resize(n);
  for (std::uint32_t i = 0; i < n; ++i) c.grain_id[i] = i;
  c.t_last.assign(n, -kInf);
  c.streak_start.assign(n, 0.0);
  c.streak.assign(n, 0);
  c.init_rank();
  c.init_rest();
}

// Checks overlaps among the loaded grains (cells are built).
void check_overlaps(const EngineCore& c) {
  const Scene& s = c.scene;
  for (std::uint32_t i = 0; i < c.grains.size(); ++i) {
    for_each_near(c, c.grains[i].cell, [&](std::uint32_t j) {
      if (j <= i) return;
      const Vec2 d = separation(c, j, c.grains[i].x, c.grains[i].y);
      const double sg = c.grains[i].r + c.grains[j].r;
      if (d.x * d.x + d.y * d.y < sg * sg * (1 - 1e-12)) {
        std::ostringstream os;
        os << s.source << ": initial grains " << i << " and " << j << " overlap (distance "
           << std::sqrt(d.x * d.x + d.y * d.y) << " < " << sg << ")";
        throw SceneError(os.str());
      }
    });
  }
}

void start(EngineCore& c) {
  check_overlaps(c);
  c.apply_layout();
  c.t_now = 0;
  c.t_offset = 0;
  c.next_sync = c.scene.sync_every;
  for (std::uint32_t i = 0; i < c.grains.size(); ++i) c.pending[i] = {};
  c.rebuild_heap();
  c.reset_checks();
}

}  // namespace

// ---------------------------------------------------------------------------
// Engine

Engine::Engine(const Scene& scene) {
  validate(scene);
  core_ = make_core(scene);
  core_->scene = scene;
  core_->rng.reseed(scene.seed);
  core_->impulse_rule =
      scene.impulse_rule == ImpulseRule::kUnbiased ? EngineCore::kImpulseUnbiased : EngineCore::kImpulseUnitNormal;
  std::vector<GrainState> grains;
  switch (scene.init) {
    case InitKind::kLattice:
      grains = lattice_state(scene);
      break;
    case InitKind::kRandom:
      grains.resize(static_cast<std::size_t>(scene.grains));
      break;
    case InitKind::kFile:
      grains = load_initial_state(scene);
      break;
    case InitKind::kCompress: {  // sizes, positions and velocities from the growth (compress.cpp)
      CompressResult grown = detail::compress(scene, core_->rng, nullptr);
      if (grown.report.outcome != CompressOutcome::kReached) throw SceneError(grown.report.message);
      compress_report_ = std::make_shared<const CompressReport>(std::move(grown.report));
      grains = std::move(grown.grains);
      break;
    }
  }
  load_state(*core_, std::move(grains), scene.init != InitKind::kFile && scene.init != InitKind::kCompress);
  start(*core_);
  core_->predict_all_grains();
}

Engine::Engine(const Scene& scene, const std::vector<GrainState>& grains) {
  validate(scene);
  core_ = make_core(scene);
  core_->scene = scene;
  core_->scene.grains = static_cast<int>(grains.size());
  core_->rng.reseed(scene.seed);
  core_->impulse_rule =
      scene.impulse_rule == ImpulseRule::kUnbiased ? EngineCore::kImpulseUnbiased : EngineCore::kImpulseUnitNormal;
  load_state(*core_, grains, false);
  start(*core_);
  core_->predict_all_grains();
}

Engine::Engine(std::unique_ptr<EngineCore> core) : core_(std::move(core)) {}
Engine::~Engine() = default;
Engine::Engine(Engine&&) noexcept = default;
Engine& Engine::operator=(Engine&&) noexcept = default;

const Scene& Engine::scene() const { return core_->scene; }
const CompressReport* Engine::compress_report() const { return compress_report_.get(); }

void Engine::attach(Observer* o) {
  auto& c = *core_;
  c.observers.add(o, "Engine::attach");
  const Snapshot s = c.snapshot_at(c.t_now);
  o->on_attach(c.scene, s.view());
}

void Engine::detach_all() { core_->observers.clear(); }

void Engine::set_sample_interval(double interval) {
  if (!(interval >= 0) || !std::isfinite(interval)) {
    throw std::invalid_argument("Engine::set_sample_interval: interval must be finite and >= 0");
  }
  core_->sample_interval = interval;
  if (interval > 0) {
    const double now = core_->abs_time();
    const double k = std::floor(now / interval) + 1.0;  // the first multiple after now
    core_->next_sample = k * interval - core_->t_offset;
  } else {
    core_->next_sample = kInf;
  }
}

RunResult Engine::run(const RunLimits& limits) {
  if (!(limits.duration >= 0)) throw std::invalid_argument("Engine::run: duration must be >= 0");
  return core_->run(limits);
}

double Engine::time() const { return core_->abs_time(); }
std::size_t Engine::grains() const { return core_->grains.size(); }
const Counters& Engine::counters() const { return core_->counters_out(); }
std::size_t Engine::waiting_grains() const { return core_->waiting; }
std::size_t Engine::resting_grains() const { return core_->sleeping; }
bool Engine::resting(std::uint32_t id) const {
  const EngineCore& c = *core_;
  if (c.gravity_factor.empty()) return false;
  for (std::uint32_t i = 0; i < c.grains.size(); ++i) {
    if (c.grain_id[i] == id) return c.is_asleep(i);
  }
  return false;
}
Snapshot Engine::snapshot() const { return core_->snapshot_at(core_->t_now); }

double Engine::kinetic_energy() const {
  const Snapshot s = snapshot();
  double e = 0;
  for (const auto& v : s.v) e += 0.5 * core_->scene.mass * norm2(v);
  return e;
}

Vec2 Engine::momentum() const {
  const Snapshot s = snapshot();
  Vec2 p{};
  for (const auto& v : s.v) p += core_->scene.mass * v;
  return p;
}

double Engine::packing_fraction() const {
  const auto& c = *core_;
  double area = 0;
  for (const auto& a : c.grains) area += std::numbers::pi * a.r * a.r;
  if (c.scene.domain == DomainKind::kChute) {
    // The bulk of the column: grains whose centres lie in the band
    // [h/4, 3h/4], h = the 90th percentile of the grains' heights (so the
    // dilute grains falling from the injection band do not count).
    const Snapshot s = snapshot();
    if (s.r.empty()) return 0;
    std::vector<double> ys(s.r.size());
    for (std::size_t i = 0; i < ys.size(); ++i) ys[i] = s.r[i].y;
    const std::size_t k = (ys.size() * 9) / 10;
    std::nth_element(ys.begin(), ys.begin() + static_cast<std::ptrdiff_t>(k), ys.end());
    const double h = ys[k], lo = 0.25 * h, hi = 0.75 * h;
    double band = 0;
    for (std::size_t i = 0; i < s.r.size(); ++i) {
      if (s.r[i].y >= lo && s.r[i].y < hi) band += std::numbers::pi * s.radius[i] * s.radius[i];
    }
    return hi > lo ? band / (c.scene.width * (hi - lo)) : 0.0;
  }
  return area / (c.scene.width * c.scene.height);
}

std::uint64_t Engine::state_hash() const {
  std::uint64_t h = 1469598103934665603ULL;
  auto mix = [&h](const void* p, std::size_t n) {
    const auto* b = static_cast<const unsigned char*>(p);
    for (std::size_t k = 0; k < n; ++k) {
      h ^= b[k];
      h *= 1099511628211ULL;
    }
  };
  const auto& c = *core_;
  for (const std::uint32_t i : c.by_rank()) {  // rank order: the same hash whatever the storage order
    const auto& a = c.grains[i];
    mix(&a.x, sizeof a.x);
    mix(&a.y, sizeof a.y);
    mix(&a.vx, sizeof a.vx);
    mix(&a.vy, sizeof a.vy);
    mix(&a.t, sizeof a.t);
    mix(&a.r, sizeof a.r);
  }
  mix(&c.t_now, sizeof c.t_now);
  mix(&c.t_offset, sizeof c.t_offset);
  mix(c.rng.state().data(), sizeof(std::uint64_t) * 4);
  mix(&c.counters.collisions, sizeof c.counters.collisions);
  mix(&c.counters.events, sizeof c.counters.events);
  return h;
}

// --- collapse-model accounting ------------------------------------------------------

const char* stop_reason_name(StopReason reason) {
  switch (reason) {
    case StopReason::kCollisions:
      return "collisions";
    case StopReason::kEvents:
      return "events";
    case StopReason::kTime:
      return "time";
    case StopReason::kCollapse:
      return "collapse";
    case StopReason::kCpuTime:
      return "cpu_time";
    case StopReason::kStalled:
      return "stalled";
    case StopReason::kNoCollisions:
      return "no_collisions";
    case StopReason::kAtRest:
      return "at_rest";
  }
  return "unknown";
}

const char* collapse_model_name(CollapseModel model) {
  switch (model) {
    case CollapseModel::kNone:
      return "none";
    case CollapseModel::kTC:
      return "tc";
    case CollapseModel::kThreshold:
      return "threshold";
  }
  return "unknown";
}

GuardStats guard_stats(const Scene& scene, const Counters& before, const Counters& after) {
  GuardStats stats;
  stats.collisions = after.collisions - before.collisions;
  stats.elastic_by_model = after.elastic_by_model - before.elastic_by_model;
  stats.elastic_fraction =
      stats.collisions > 0 ? static_cast<double>(stats.elastic_by_model) / static_cast<double>(stats.collisions) : 0.0;
  stats.effective_mu = scene.mu * (1.0 - stats.elastic_fraction) + stats.elastic_fraction;
  stats.energy_dissipated = after.energy_dissipated - before.energy_dissipated;
  stats.energy_kept = after.energy_kept_by_model - before.energy_kept_by_model;
  const double total = stats.energy_dissipated + stats.energy_kept;
  stats.energy_kept_fraction = total > 0.0 ? stats.energy_kept / total : 0.0;
  return stats;
}

std::string guard_warning(const Scene& scene, const GuardStats& stats, double threshold) {
  if (scene.collapse_model == CollapseModel::kNone || !(stats.elastic_fraction > threshold)) return {};
  const bool tc = scene.collapse_model == CollapseModel::kTC;
  std::ostringstream os;
  os.precision(4);
  os << "the collapse model made " << 100.0 * stats.elastic_fraction << "% of the pair collisions elastic ("
     << scene.source << ": collisions.collapse_model = \"" << collapse_model_name(scene.collapse_model) << "\", "
     << (tc ? "collisions.tc = " : "collisions.v_threshold = ") << (tc ? scene.tc : scene.v_threshold)
     << "): the restitution applied averages " << stats.effective_mu << ", not mu = " << scene.mu << ", and "
     << 100.0 * stats.energy_kept_fraction << "% of the dissipation was removed; lower "
     << (tc ? "collisions.tc" : "collisions.v_threshold")
     << " (docs/tradeoffs.md measures what each value changes), or set collisions.collapse_model = \"none\" if the "
        "scene does not collapse without it";
  return os.str();
}

}  // namespace granular
