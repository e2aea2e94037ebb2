// The kinematics layer: see kinematics.hpp (private) and
// granular/estimators/kinematics.hpp (what the pieces mean).
//
// Exactness. Between two of its events a grain moves on
// r(s) = r0 + v0 s + g s^2 / 2. Each coordinate is monotone on at most two
// pieces (split at the apex s* = -v/g), so the grid lines it meets are those
// between the cell it starts in and the cell of the piece's end; each crossing
// time solves one quadratic (cancellation-free root, clamped to the piece).
// The cell a grain is in is *tracked*: it changes only by the crossings
// delivered, so the content of a cell, the flux through its faces and the
// impulses delivered in it are consistent by construction (momentum and energy
// balance per cell hold to rounding). The engine's positions are adopted at
// each event when they fall in the tracked cell (they always do, except within
// rounding of a face).
#include "kinematics.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "granular/dispatch.hpp"

namespace granular::estimators {
namespace {

std::int32_t floor_div(std::int32_t a, std::int32_t n) {
  std::int32_t q = a / n;
  if ((a % n != 0) && ((a < 0) != (n < 0))) --q;
  return q;
}

// Whether the apex s* = -v/g of p(s) = p0 + v s + g s^2/2 lies in (0, S).
inline bool apex_inside(double v, double g, double S) {
  return g != 0.0 && ((v > 0.0) != (g > 0.0)) && v != 0.0 && std::abs(v) < std::abs(g) * S;
}

// floor(z) as an integer, z clamped to +-2e9 (the same value as std::floor
// for every z in range, without the libm call).
inline std::int32_t ifloor(double z) {
  z = std::clamp(z, -2.0e9, 2.0e9);
  const auto i = static_cast<std::int32_t>(z);
  return i - (static_cast<double>(i) > z ? 1 : 0);
}

// A piece with its exact integrals: r(s) = r + v s + g s^2/2, v(s) = v + g s
// on [0, dt]; int (|v|^2/2) v ds only when `energy` (a quartic in dt).
[[gnu::always_inline]] inline FlightPiece make_piece(double t, double dt, Vec2 r, Vec2 v, std::int32_t cell, Vec2 g,
                                                     bool energy) {
  const double d2 = 0.5 * dt * dt, d3 = dt * dt * dt / 3.0;
  FlightPiece p;
  p.t = t;
  p.dt = dt;
  p.r = r;
  p.v = v;
  p.cell = cell;
  p.iv = {v.x * dt + g.x * d2, v.y * dt + g.y * d2};
  p.ixx = v.x * v.x * dt + 2.0 * v.x * g.x * d2 + g.x * g.x * d3;
  p.ixy = v.x * v.y * dt + (v.x * g.y + g.x * v.y) * d2 + g.x * g.y * d3;
  p.iyy = v.y * v.y * dt + 2.0 * v.y * g.y * d2 + g.y * g.y * d3;
  p.ir = {r.x * dt + v.x * d2 + g.x * d3 * 0.5, r.y * dt + v.y * d2 + g.y * d3 * 0.5};
  if (energy) {
    // |v(s)|^2/2 = a + b s + c s^2;  (a + b s + c s^2)(v + g s) integrated.
    const double a = 0.5 * dot(v, v), b = dot(v, g), c = 0.5 * dot(g, g);
    const double d4 = 0.25 * dt * dt * dt * dt;
    p.ikev = {a * v.x * dt + (a * g.x + b * v.x) * d2 + (b * g.x + c * v.x) * d3 + c * g.x * d4,
              a * v.y * dt + (a * g.y + b * v.y) * d2 + (b * g.y + c * v.y) * d3 + c * g.y * d4};
  }
  return p;
}

// Every cache line of [p, p + bytes) requested for writing.
inline void prefetch_lines(const void* p, std::size_t bytes) {
  const auto a = reinterpret_cast<std::uintptr_t>(p);
  for (std::uintptr_t l = a & ~std::uintptr_t{63}; l < a + bytes; l += 64) {
    __builtin_prefetch(reinterpret_cast<const void*>(l), 1);
  }
}

inline void add_to(FlightPiece& a, const FlightPiece& p) {
  a.dt += p.dt;
  a.iv += p.iv;
  a.ixx += p.ixx;
  a.ixy += p.ixy;
  a.iyy += p.iyy;
  a.ir += p.ir;
  a.ikev += p.ikev;
}

}  // namespace

Kinematics::Kinematics(const Scene& scene, const CommonConfig& config)
    : scene_(scene),
      config_(config),
      grid_(config.grid),
      hx_(config.grid.hx()),
      hy_(config.grid.hy()),
      g_(scene.gravity),
      ax_(static_cast<unsigned>(config.grid.nx), config.grid.x0, config.grid.x1),
      ay_(static_cast<unsigned>(config.grid.ny), config.grid.y0, config.grid.y1),
      cx_(static_cast<unsigned>(config.grid.nx), config.grid.x0, config.grid.x1),
      cy_(static_cast<unsigned>(config.grid.ny), config.grid.y0, config.grid.y1) {
  mass_ = scene.mass;  // every grain has the scene's mass (Scene::mass)
  inv_hx_ = 1.0 / hx_;
  inv_hy_ = 1.0 / hy_;
}

bool Kinematics::matches(const CommonConfig& c) const {
  return c.grid == grid_ && c.window == config_.window && c.t0 == config_.t0;
}

void Kinematics::add(Estimator* m) {
  if (active_) throw std::logic_error("Kinematics::add: already attached");
  members_.push_back(m);
  const std::uint32_t n = m->needs();
  needs_ |= n;
  // An estimator that takes the Branch is not also given the bare collision.
  const std::uint32_t lists = (n & kNeedBranches) ? n & ~kNeedPairs : n;
  add_by_mask(m, lists,
              {{kNeedFlights, &flight_members_},
               {kNeedBranches, &branch_members_},
               {kNeedPairs, &pair_members_},
               {kNeedPoints, &point_members_},
               {kNeedSamples, &sample_members_}});
  track_ = (needs_ & kNeedFlights) != 0;
  energy_flux_ = (needs_ & kNeedEnergyFlux) != 0;
  m->feeder_ = this;
}

std::uint32_t Kinematics::wants() const {
  std::uint32_t w = 0;
  if (needs_ & (kNeedFlights | kNeedBranches | kNeedPairs)) w |= kPairEvents;
  if (needs_ & (kNeedFlights | kNeedPoints)) w |= kWallEvents | kSieveEvents | kInjectionEvents | kRestEvents;
  if (needs_ & kNeedSamples) w |= kSampleEvents;
  return w;
}

// --- geometry -------------------------------------------------------------------

std::int32_t Kinematics::index_x(double x) const {
  return grid_.periodic_x ? static_cast<std::int32_t>(cx_.index(x)) : static_cast<std::int32_t>(ax_.index(x));
}
std::int32_t Kinematics::index_y(double y) const {
  return grid_.periodic_y ? static_cast<std::int32_t>(cy_.index(y)) : static_cast<std::int32_t>(ay_.index(y));
}

std::int32_t Kinematics::flat_xface(std::int32_t line, std::int32_t iy) const {
  if (grid_.periodic_x) line = wrap(line, grid_.nx);
  if (grid_.periodic_y) iy = wrap(iy, grid_.ny);
  if (line < 0 || line > grid_.nx || iy < 0 || iy >= grid_.ny) return -1;
  return grid_.xface(line, iy);
}

std::int32_t Kinematics::flat_yface(std::int32_t ix, std::int32_t line) const {
  if (grid_.periodic_x) ix = wrap(ix, grid_.nx);
  if (grid_.periodic_y) line = wrap(line, grid_.ny);
  if (ix < 0 || ix >= grid_.nx || line < 0 || line > grid_.ny) return -1;
  return grid_.yface(ix, line);
}

// Grid lines met by p(s) = p0 + v s + g s^2 / 2 for s in [s_lo, s_hi], starting
// in cell idx; appended to `out` in order of s.
void Kinematics::axis_crossings(double p0, double v, double g, double s_lo, double s_hi, std::int32_t idx,
                                double origin, double h, double inv_h, std::vector<Cross>& out) const {
  const auto pos = [&](double s) { return p0 + (v + 0.5 * g * s) * s; };
  const auto solve = [&](double level, double lo, double hi) {
    // 0.5 g s^2 + v s + c = 0, the root in [lo, hi] (exactly one exists there).
    const double c = p0 - level;
    double s;
    if (g == 0.0) {
      s = -c / v;
    } else {
      const double disc = std::max(v * v - 2.0 * g * c, 0.0);
      const double q = -0.5 * (v + std::copysign(std::sqrt(disc), v));
      if (q == 0.0) {
        s = lo;
      } else {
        const double r1 = 2.0 * q / g, r2 = c / q;
        const auto dist = [&](double r) { return r < lo ? lo - r : (r > hi ? r - hi : 0.0); };
        s = dist(r1) <= dist(r2) ? r1 : r2;
      }
    }
    return std::clamp(s, lo, hi);
  };
  const auto monotone = [&](double lo, double hi) {
    const double p_lo = pos(lo), p_hi = pos(hi);
    const std::int32_t i_end = ifloor((p_hi - origin) * inv_h);
    if (p_hi > p_lo) {
      for (std::int32_t line = idx + 1; line <= i_end; ++line) {
        out.push_back({solve(origin + line * h, lo, hi), line, 1});
      }
      idx = std::max(idx, i_end);
    } else if (p_hi < p_lo) {
      for (std::int32_t line = idx; line > i_end; --line) {
        out.push_back({solve(origin + line * h, lo, hi), line, -1});
      }
      idx = std::min(idx, i_end);
    }
  };
  if (g != 0.0) {
    const double apex = -v / g;
    if (apex > s_lo && apex < s_hi) {
      monotone(s_lo, apex);
      monotone(apex, s_hi);
      return;
    }
  }
  monotone(s_lo, s_hi);
}

template <class Sink>
void Kinematics::walk(const Track& g, std::uint32_t id, double t_end, Track& end, Sink&& sink) const {
  end = g;
  const Vec2 gv = gravity_of(id);  // a resting grain: no gravity (and velocity 0)
  const double S = t_end - g.t;
  if (!(S > 0.0)) return;
  const double xe = g.x + (g.vx + 0.5 * gv.x * S) * S;
  const double ye = g.y + (g.vy + 0.5 * gv.y * S) * S;
  // The common case: the flight stays in one window and one cell. The test
  // computes exactly the cell indices the general walk below would (at the
  // end, and at the apex of each coordinate's parabola inside the flight), so
  // both paths give the same result.
  if (g.t >= win_lo_ && t_end < win_hi_) {
    bool stays = ifloor((xe - grid_.x0) * inv_hx_) == g.ix && ifloor((ye - grid_.y0) * inv_hy_) == g.iy;
    if (stays && apex_inside(g.vx, gv.x, S)) {
      const double apex = -g.vx / gv.x;
      if (apex > 0.0 && apex < S)
        stays = ifloor((g.x + (g.vx + 0.5 * gv.x * apex) * apex - grid_.x0) * inv_hx_) == g.ix;
    }
    if (stays && apex_inside(g.vy, gv.y, S)) {
      const double apex = -g.vy / gv.y;
      if (apex > 0.0 && apex < S)
        stays = ifloor((g.y + (g.vy + 0.5 * gv.y * apex) * apex - grid_.y0) * inv_hy_) == g.iy;
    }
    if (stays) {
      const std::int32_t c = flat_cell(g.ix, g.iy);
      if (c >= 0) {
        one_piece_[0] = make_piece(g.t, S, {g.x, g.y}, {g.vx, g.vy}, c, gv, energy_flux_);
        Flight f;
        f.id = id;
        f.mass = mass_;
        f.radius = g.r;
        f.g = gv;
        f.window = win_k_;
        f.pieces = std::span<const FlightPiece>(one_piece_, 1);
        sink(f);
      }
      end.t = t_end;
      end.x = xe;
      end.y = ye;
      end.vx = g.vx + gv.x * S;
      end.vy = g.vy + gv.y * S;
      return;
    }
  }
  std::int32_t ix = g.ix, iy = g.iy;
  const double w = config_.window, t0 = config_.t0;
  std::int64_t k = window_of(g.t, t0, w);
  double s_a = 0.0;
  for (;;) {
    const double edge = t0 + static_cast<double>(k + 1) * w;
    const bool last = edge >= t_end;
    const double s_b = last ? S : edge - g.t;
    if (s_b > s_a) {
      xs_.clear();
      ys_.clear();
      axis_crossings(g.x, g.vx, gv.x, s_a, s_b, ix, grid_.x0, hx_, inv_hx_, xs_);
      axis_crossings(g.y, g.vy, gv.y, s_a, s_b, iy, grid_.y0, hy_, inv_hy_, ys_);
      pieces_.clear();
      crossings_.clear();
      double s_prev = s_a;
      const auto piece = [&](double s0, double s1) {
        if (!(s1 > s0)) return;
        const std::int32_t c = flat_cell(ix, iy);
        if (c < 0) return;
        // The position along the flight, brought into the box in a periodic
        // grid (consistent with the cell).
        double px = g.x + (g.vx + 0.5 * gv.x * s0) * s0, py = g.y + (g.vy + 0.5 * gv.y * s0) * s0;
        if (grid_.periodic_x) px -= floor_div(ix, grid_.nx) * (grid_.x1 - grid_.x0);
        if (grid_.periodic_y) py -= floor_div(iy, grid_.ny) * (grid_.y1 - grid_.y0);
        pieces_.push_back(
            make_piece(g.t + s0, s1 - s0, {px, py}, {g.vx + gv.x * s0, g.vy + gv.y * s0}, c, gv, energy_flux_));
      };
      std::size_t a = 0, b = 0;
      while (a < xs_.size() || b < ys_.size()) {
        const bool take_x = b >= ys_.size() || (a < xs_.size() && xs_[a].s <= ys_[b].s);
        const Cross& c = take_x ? xs_[a++] : ys_[b++];
        const double s = std::max(c.s, s_prev);
        piece(s_prev, s);
        const std::int32_t f = take_x ? flat_xface(c.line, iy) : flat_yface(ix, c.line);
        if (f >= 0) {
          crossings_.push_back({g.t + s, {g.vx + gv.x * s, g.vy + gv.y * s}, f, take_x ? Axis::kX : Axis::kY, c.dir});
        }
        if (take_x) {
          ix += c.dir;
        } else {
          iy += c.dir;
        }
        s_prev = s;
      }
      piece(s_prev, s_b);
      if (!pieces_.empty() || !crossings_.empty()) {
        Flight f;
        f.id = id;
        f.mass = mass_;
        f.radius = g.r;
        f.g = gv;
        f.window = k;
        f.pieces = pieces_;
        f.crossings = crossings_;
        sink(f);
      }
      s_a = s_b;
    }
    if (last) break;
    ++k;
  }
  end.t = t_end;
  end.x = xe;
  end.y = ye;
  end.vx = g.vx + gv.x * S;
  end.vy = g.vy + gv.y * S;
  if (grid_.periodic_x) {
    const std::int32_t shift = floor_div(ix, grid_.nx);
    ix -= shift * grid_.nx;
    end.x -= shift * (grid_.x1 - grid_.x0);
  }
  if (grid_.periodic_y) {
    const std::int32_t shift = floor_div(iy, grid_.ny);
    iy -= shift * grid_.ny;
    end.y -= shift * (grid_.y1 - grid_.y0);
  }
  end.ix = ix;
  end.iy = iy;
}

void Kinematics::deliver_to(Estimator& m, const Flight& f, Sums& out) const {
  const double since = m.since_;
  const double start = !f.pieces.empty() ? f.pieces.front().t : f.crossings.front().t;
  if (!(start < since)) {
    m.on_flight(f, out);
    return;
  }
  // The estimator was reset after this flight began: only the part from
  // `since` on counts.
  clip_pieces_.clear();
  clip_crossings_.clear();
  const double eps = 1e-12 * std::max(1.0, std::abs(since));  // a piece ending at `since` up to rounding
  for (const FlightPiece& p : f.pieces) {
    const double end = p.t + p.dt;
    if (end <= since + eps) continue;
    if (p.t >= since) {
      clip_pieces_.push_back(p);
    } else {
      const double cut = since - p.t;
      clip_pieces_.push_back(make_piece(since, end - since, p.r + (p.v + 0.5 * cut * f.g) * cut, p.v + f.g * cut,
                                        p.cell, f.g, energy_flux_));
    }
  }
  for (const FaceCrossing& c : f.crossings) {
    if (c.t >= since) clip_crossings_.push_back(c);
  }
  if (clip_pieces_.empty() && clip_crossings_.empty()) return;
  Flight g = f;
  g.pieces = clip_pieces_;
  g.crossings = clip_crossings_;
  m.on_flight(g, out);
}

void Kinematics::deliver(const Flight& f) const {
  const double start = !f.pieces.empty() ? f.pieces.front().t : f.crossings.front().t;
  for (Estimator* m : flight_members_) {
    if (start >= m->since_) {
      m->on_flight(f, m->sums_);  // the common case: no clipping
    } else {
      deliver_to(*m, f, m->sums_);
    }
    m->results_valid_ = false;
  }
}

// --- events ---------------------------------------------------------------------------

void Kinematics::attach(const Sample& s) {
  if (active_) commit();
  const std::size_t n = s.r.size();
  grains_.assign(n, Grain{});
  for (std::size_t i = 0; i < n; ++i) {
    grains_[i].acc.p.cell = -1;
    Track& g = grains_[i].track;
    g.t = s.time;
    g.x = s.r[i].x;
    g.y = s.r[i].y;
    g.vx = s.v[i].x;
    g.vy = s.v[i].y;
    g.r = i < s.radius.size() ? s.radius[i] : 1.0;
    g.ix = index_x(g.x);
    g.iy = index_y(g.y);
  }
  asleep_.assign(s.asleep.begin(), s.asleep.end());
  now_ = s.time;
  win_hi_ = -1.0;
  set_now(s.time);
  active_ = true;
  for (Estimator* m : members_) {
    m->since_ = now_;
    m->touch();
  }
  max_since_ = now_;
}

void Kinematics::set_now(double t) {
  now_ = std::max(now_, t);
  if (now_ >= win_hi_ || now_ < win_lo_) {
    win_k_ = window_of(now_, config_.t0, config_.window);
    win_lo_ = config_.t0 + static_cast<double>(win_k_) * config_.window;
    win_hi_ = config_.t0 + static_cast<double>(win_k_ + 1) * config_.window;
  }
}

void Kinematics::flush(std::uint32_t id) {
  Grain& gr = grains_[id];
  Acc& a = gr.acc;
  if (a.p.cell < 0) return;
  Flight f;
  f.id = id;
  f.mass = mass_;
  f.radius = gr.track.r;
  f.g = gravity_of(id);
  f.window = a.window;
  f.pieces = std::span<const FlightPiece>(&a.p, 1);
  deliver(f);
  a.p.cell = -1;
}

void Kinematics::flush_all() {
  for (std::uint32_t i = 0; i < grains_.size(); ++i) flush(i);
}

void Kinematics::aggregate(std::uint32_t id, std::int64_t window, const FlightPiece& p) {
  Acc& a = grains_[id].acc;
  if (a.p.cell == p.cell && a.window == window) {
    add_to(a.p, p);
    return;
  }
  flush(id);
  a.p = p;
  a.window = window;
}

void Kinematics::advance(std::uint32_t id, double t) {
  Track& g = grains_[id].track;
  if (!g.alive()) return;
  Track end;
  if (g.t < max_since_) {
    // The flight began before a member's reset: delivered at once, clipped
    // for that member (the summed piece was flushed at the reset).
    flush(id);
    walk(g, id, t, end, [&](const Flight& f) { deliver(f); });
  } else {
    walk(g, id, t, end, [&](const Flight& f) {
      for (const FlightPiece& p : f.pieces) aggregate(id, f.window, p);
      if (!f.crossings.empty()) {
        Flight c = f;
        c.pieces = {};
        deliver(c);
      }
    });
  }
  g = end;
}

void Kinematics::snap(Track& g, Vec2 r) const {
  // The engine's position is in the tracked cell (compared as the walk
  // computes cells; periodic positions are in the box already).
  if (ifloor((r.x - grid_.x0) * inv_hx_) == g.ix && ifloor((r.y - grid_.y0) * inv_hy_) == g.iy) {
    g.x = r.x;
    g.y = r.y;
  }
}

void Kinematics::point(PointKind kind, double time, std::uint32_t id, const Track& g, Vec2 vb, Vec2 va) {
  if (point_members_.empty()) return;
  PointEvent p;
  p.kind = kind;
  p.time = time;
  p.window = window_of(time, config_.t0, config_.window);
  p.cell = flat_cell(g.ix, g.iy);
  p.id = id;
  p.mass = mass_;
  p.r = {g.x, g.y};
  p.v_before = vb;
  p.v_after = va;
  for (Estimator* m : point_members_) {
    m->on_point(p, m->sums_);
    m->touch();
  }
}

void Kinematics::branch(const PairCollision& e, Vec2 r1, std::int32_t ix1, std::int32_t iy1, Vec2 r2, std::int32_t ix2,
                        std::int32_t iy2, double m1, double m2) {
  if (branch_members_.empty()) {
    pair_only(e, m1, m2);
    return;
  }
  // Periodic image of grain 2 nearest to grain 1.
  if (grid_.periodic_x) {
    const double W = grid_.x1 - grid_.x0;
    const double k = -std::round((r2.x - r1.x) / W);
    r2.x += k * W;
    ix2 += static_cast<std::int32_t>(k) * grid_.nx;
  }
  if (grid_.periodic_y) {
    const double H = grid_.y1 - grid_.y0;
    const double k = -std::round((r2.y - r1.y) / H);
    r2.y += k * H;
    iy2 += static_cast<std::int32_t>(k) * grid_.ny;
  }
  xs_.clear();
  ys_.clear();
  const auto lines = [](double p1, double p2, std::int32_t i1, std::int32_t i2, double origin, double h,
                        std::vector<Cross>& out) {
    const double d = p2 - p1;
    const auto frac = [&](std::int32_t line) {
      if (d == 0.0) return 0.0;
      return std::clamp((origin + line * h - p1) / d, 0.0, 1.0);
    };
    if (i2 > i1) {
      for (std::int32_t line = i1 + 1; line <= i2; ++line) out.push_back({frac(line), line, 1});
    } else {
      for (std::int32_t line = i1; line > i2; --line) out.push_back({frac(line), line, -1});
    }
  };
  lines(r1.x, r2.x, ix1, ix2, grid_.x0, hx_, xs_);
  lines(r1.y, r2.y, iy1, iy2, grid_.y0, hy_, ys_);
  bpieces_.clear();
  bcross_.clear();
  std::int32_t ix = ix1, iy = iy1;
  double s_prev = 0.0;
  const auto piece = [&](double s0, double s1) {
    if (!(s1 > s0)) return;
    const std::int32_t c = flat_cell(ix, iy);
    if (c >= 0) bpieces_.push_back({c, s1 - s0});
  };
  std::size_t a = 0, b = 0;
  while (a < xs_.size() || b < ys_.size()) {
    const bool take_x = b >= ys_.size() || (a < xs_.size() && xs_[a].s <= ys_[b].s);
    const Cross& c = take_x ? xs_[a++] : ys_[b++];
    const double s = std::max(c.s, s_prev);
    piece(s_prev, s);
    const std::int32_t f = take_x ? flat_xface(c.line, iy) : flat_yface(ix, c.line);
    if (f >= 0) bcross_.push_back({e.time, {}, f, take_x ? Axis::kX : Axis::kY, c.dir});
    if (take_x) {
      ix += c.dir;
    } else {
      iy += c.dir;
    }
    s_prev = s;
  }
  piece(s_prev, 1.0);
  Branch br;
  br.event = &e;
  br.window = window_of(e.time, config_.t0, config_.window);
  br.cell1 = flat_cell(ix1, iy1);
  br.cell2 = flat_cell(ix2, iy2);
  br.r12 = e.q * e.distance;
  br.mass1 = m1;
  br.mass2 = m2;
  br.pieces = bpieces_;
  br.crossings = bcross_;
  for (Estimator* m : branch_members_) {
    m->on_branch(br, m->sums_);
    m->touch();
  }
  for (Estimator* m : pair_members_) {
    m->on_branch(br, m->sums_);
    m->touch();
  }
}

void Kinematics::pair_only(const PairCollision& e, double m1, double m2) {
  if (pair_members_.empty()) return;
  Branch br;
  br.event = &e;
  br.window = window_of(e.time, config_.t0, config_.window);
  br.r12 = e.q * e.distance;
  br.mass1 = m1;
  br.mass2 = m2;
  for (Estimator* m : pair_members_) {
    m->on_branch(br, m->sums_);
    m->touch();
  }
}

void Kinematics::prefetch(const PairCollision& e) const {
  if (track_ && e.i < grains_.size() && e.j < grains_.size()) {
    // A Grain spans several cache lines: the track first, the summed piece after.
    prefetch_lines(&grains_[e.i], sizeof(Grain));
    prefetch_lines(&grains_[e.j], sizeof(Grain));
  }
  for (const Estimator* m : branch_members_) m->prefetch(e.i, e.j);
  for (const Estimator* m : pair_members_) m->prefetch(e.i, e.j);
}

void Kinematics::pair(const PairCollision& e) {
  if (!active_) throw std::logic_error("estimator: a pair event arrived before on_attach");
  set_now(e.time);
  if (track_) {
    advance(e.i, e.time);
    advance(e.j, e.time);
    Track& a = grains_[e.i].track;
    Track& b = grains_[e.j].track;
    snap(a, e.r1);
    snap(b, e.r2);
    branch(e, {a.x, a.y}, a.ix, a.iy, {b.x, b.y}, b.ix, b.iy, mass_, mass_);
    a.vx = e.v1_after.x;
    a.vy = e.v1_after.y;
    b.vx = e.v2_after.x;
    b.vy = e.v2_after.y;
  } else if (branch_members_.empty()) {
    pair_only(e, mass_, mass_);
  } else {
    branch(e, e.r1, index_x(e.r1.x), index_y(e.r1.y), e.r2, index_x(e.r2.x), index_y(e.r2.y), mass_, mass_);
  }
}

void Kinematics::wall(const WallCollision& e) {
  if (!active_) throw std::logic_error("estimator: a wall event arrived before on_attach");
  set_now(e.time);
  if (track_) {
    advance(e.id, e.time);
    Track& g = grains_[e.id].track;
    snap(g, e.r);
    point(PointKind::kWall, e.time, e.id, g, {g.vx, g.vy}, e.v_after);
    g.vx = e.v_after.x;
    g.vy = e.v_after.y;
  } else {
    const Track g = track_at(e.r);
    point(PointKind::kWall, e.time, e.id, g, e.v_before, e.v_after);
  }
}

void Kinematics::sieve(const SieveEvent& e) {
  if (!active_) throw std::logic_error("estimator: a sieve event arrived before on_attach");
  set_now(e.time);
  const bool escaped = e.outcome == SieveOutcome::kEscaped;
  const PointKind kind = escaped ? PointKind::kEscape : PointKind::kSieveReflection;
  if (track_) {
    advance(e.id, e.time);
    Track& g = grains_[e.id].track;
    snap(g, e.r);
    const Vec2 vb{g.vx, g.vy};
    point(kind, e.time, e.id, g, vb, escaped ? Vec2{} : e.v_after);
    if (escaped) {
      flush(e.id);
      g.r = -1.0;
    } else {
      g.vx = e.v_after.x;
      g.vy = e.v_after.y;
    }
  } else {
    const Track g = track_at(e.r);
    point(kind, e.time, e.id, g, e.v_before, escaped ? Vec2{} : e.v_after);
  }
}

void Kinematics::injection(const Injection& e) {
  if (!active_) throw std::logic_error("estimator: an injection event arrived before on_attach");
  set_now(e.time);
  Track g = track_at(e.r);
  g.t = e.time;
  g.vx = e.v.x;
  g.vy = e.v.y;
  g.r = e.radius;
  if (track_) {
    flush(e.id);  // (flushed at the escape already)
    grains_[e.id].track = g;
  }
  if (!asleep_.empty()) asleep_[e.id] = 0;
  point(PointKind::kInjection, e.time, e.id, g, {}, e.v);
}

// A sleep stops the grain's flight where it is (its kinetic energy leaves
// there: PointKind::kSleep) and walks it on as fixed; a wake restarts it
// from rest under gravity. The flight so far is delivered first, so that no
// summed piece mixes the two motions.
void Kinematics::rest(const RestChange& e) {
  if (!active_) throw std::logic_error("estimator: a rest event arrived before on_attach");
  set_now(e.time);
  const PointKind kind = e.asleep ? PointKind::kSleep : PointKind::kWake;
  if (asleep_.empty()) asleep_.assign(grains_.size(), 0);
  if (e.id >= asleep_.size()) throw std::invalid_argument("estimator: a rest event names a grain out of range");
  if (track_) {
    advance(e.id, e.time);
    flush(e.id);
    Track& g = grains_[e.id].track;
    snap(g, e.r);
    point(kind, e.time, e.id, g, {g.vx, g.vy}, {});
    g.vx = 0.0;
    g.vy = 0.0;
  } else {
    const Track g = track_at(e.r);
    point(kind, e.time, e.id, g, e.v_before, {});
  }
  asleep_[e.id] = e.asleep ? 1 : 0;
}

void Kinematics::sample(const Sample& s) {
  if (!active_) throw std::logic_error("estimator: a sample arrived before on_attach");
  if (sample_members_.empty()) return;
  set_now(s.time);
  const std::int64_t k = window_of(s.time, config_.t0, config_.window);
  for (Estimator* m : sample_members_) {
    m->on_state_sample(s, k, m->sums_);
    m->touch();
  }
}

void Kinematics::run_end(double time) {
  if (!active_) return;
  set_now(time);
}

void Kinematics::commit() {
  if (!active_) return;
  if (track_) {
    for (std::uint32_t i = 0; i < grains_.size(); ++i) advance(i, now_);
    flush_all();
  }
  for (Estimator* m : members_) {
    if (m->since_ < now_) m->sums_.add_observed_interval(m->since_, now_, config_.t0, config_.window);
    m->since_ = now_;
    m->touch();
  }
}

void Kinematics::pending(const Estimator& member, Sums& out) const {
  if (!active_) return;
  Estimator& m = const_cast<Estimator&>(member);  // on_flight writes only to `out`
  if (track_ && (m.needs() & kNeedFlights)) {
    Track end;
    for (std::uint32_t i = 0; i < grains_.size(); ++i) {
      const Grain& gr = grains_[i];
      if (gr.acc.p.cell >= 0) {  // the summed stay so far
        Flight f;
        f.id = i;
        f.mass = mass_;
        f.radius = gr.track.r;
        f.g = gravity_of(i);
        f.window = gr.acc.window;
        f.pieces = std::span<const FlightPiece>(&gr.acc.p, 1);
        deliver_to(m, f, out);
      }
      const Track& g = gr.track;
      if (!g.alive()) continue;
      walk(g, i, now_, end, [&](const Flight& f) { deliver_to(m, f, out); });
    }
  }
  if (m.since_ < now_) out.add_observed_interval(m.since_, now_, config_.t0, config_.window);
}

}  // namespace granular::estimators
