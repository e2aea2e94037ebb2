// granular — the scene-specialised event loop.
//
// Impl<kGravity, kPeriodic, kSieve> is chosen once per scene (make_core), so a
// feature the scene does not use is compiled out of the event loop: without
// gravity flights are straight lines, without walls there are no wall tests,
// without a sieve there is no random draw or injection path.
//
// Numerical conventions
// - Pair times: with d = r_j - r_i, u = v_j - v_i (relative motion is linear
//   even under uniform gravity), b = d.u, c = |d|^2 - sigma^2, a = |u|^2, the
//   contact time is tau = c / (-b + sqrt(b^2 - a c)) for b < 0 (the stable
//   form: no cancellation). Overlapping (c <= 0) and approaching (b < 0) pairs,
//   which only rounding can produce, collide now (tau = 0); receding pairs
//   never do.
// - Walls, floor and cell faces: the first tau >= 0 with
//   D - w tau - a tau^2 / 2 = 0 (D distance, w speed and a acceleration toward
//   the face), again in cancellation-free form (first_hit below).
#include <algorithm>
#include <cmath>
#include <ctime>
#include <numeric>
#include <sstream>
#include <stdexcept>

#include "engine_core.hpp"
#include "pair_scan.hpp"
#include "rest.hpp"

namespace granular {
namespace {

using detail::Grain;
using detail::kInf;
using detail::Pending;

// First tau >= 0 at which a point at distance D >= 0 from a face, moving
// toward it with speed w and acceleration a, reaches it; kInf if never.
[[gnu::always_inline]] inline double first_hit(double D, double w, double a) {
  if (D <= 0.0) {  // on the face (rounding): only if moving or turning toward it
    if (w > 0.0) return 0.0;
    if (a > 0.0) return w == 0.0 ? 0.0 : -2.0 * w / a;
    return kInf;
  }
  if (a == 0.0) return w > 0.0 ? D / w : kInf;
  const double disc = w * w + 2.0 * a * D;
  if (disc < 0.0) return kInf;  // turns back before the face
  const double s = std::sqrt(disc);
  if (w > 0.0) return 2.0 * D / (w + s);  // smallest positive root, stable
  if (a > 0.0) return (s - w) / a;        // w <= 0: both terms positive
  return kInf;
}

template <bool kGravity>
inline double first_hit_g(double D, double w, double a) {
  if constexpr (kGravity) {
    return first_hit(D, w, a);
  } else {
    (void)a;
    if (D <= 0.0) return w > 0.0 ? 0.0 : kInf;
    return w > 0.0 ? D / w : kInf;
  }
}

template <bool kGravity, bool kPeriodic, bool kSieve>
class Impl final : public EngineCore {
 public:
  RunResult run(const RunLimits& limits) override;

  void predict_all_grains() override {
    size_scratch();
    // In rank order: each grain is advanced to t_now before its scan, so the
    // order decides which partners are extrapolated and which are already
    // there (the rounding), as in the row-major engine.
    for (const std::uint32_t i : by_rank()) {
      if (grains[i].cell == detail::kParked) continue;  // keeps its retry event
      if (is_asleep(i)) continue;                       // resting: no event until woken
      advance(grains[i], t_now);
      predict_pairs(i);
      predict_bound(i);
    }
    rebuild_heap();
  }

 private:
  double gx() const { return scene.gravity.x; }
  double gy() const { return scene.gravity.y; }

  void advance(Grain& a, double T) const {
    const double dt = T - a.t;
    if constexpr (kGravity) {
      a.x += (a.vx + 0.5 * gx() * dt) * dt;
      a.y += (a.vy + 0.5 * gy() * dt) * dt;
      a.vx += gx() * dt;
      a.vy += gy() * dt;
    } else {
      a.x += a.vx * dt;
      a.y += a.vy * dt;
    }
    a.t = T;
  }

  void wrap(double& dx, double& dy) const {
    if constexpr (kPeriodic) {
      const double W = scene.width, H = scene.height;
      if (dx > 0.5 * W) {
        dx -= W;
      } else if (dx < -0.5 * W) {
        dx += W;
      }
      if (dy > 0.5 * H) {
        dy -= H;
      } else if (dy < -0.5 * H) {
        dy += H;
      }
    } else {
      (void)dx;
      (void)dy;
    }
  }

  // Scratch of the pair scans: the gathered candidates of up to 9 cells and
  // pass 1's survivors (pair_scan.hpp, scan_gathered). Sized from the cell
  // capacity by size_scratch() before any scan.
  std::vector<std::uint32_t> cand_, sj_;
  std::vector<double> sbb_, sc2_, saa_;

  void size_scratch() {
    // The kernels pad the candidates and their scratch to a multiple of four
    // (pass1_avx2: n + 3 entries) and gather writes kGatherCopy slots past a
    // cell's members: the kGatherCopy spare entries cover both.
    static_assert(detail::CellLists::kGatherCopy >= 3,
                  "the pair scan's AVX2 pass writes 3 entries past the candidates");
    const std::size_t need = 9 * static_cast<std::size_t>(cell_cap) + detail::CellLists::kGatherCopy;
    if (cand_.size() >= need) return;
    cand_.resize(need);
    sj_.resize(need);
    sbb_.resize(need);
    sc2_.resize(need);
    saa_.resize(need);
  }

  // Pair prediction of grain i (at local time T == its t) against the n
  // candidates gathered in cand_; keeps the earliest in (best, partner)
  // (pair_scan.hpp).
  // (Forced inline, like the walk below: left to the inliner, the kernel and
  // the walk were outlined from predict_pairs once the tie rank and the cell
  // order were added, 9% more instructions per collision on the chute.)
  [[gnu::always_inline]] void scan_candidates(std::uint32_t i, std::uint32_t n, double& best, std::uint32_t& partner) {
    if (sleeping > 0) {  // the scalar scan skips resting grains (gravity_factor 0): scan_resting predicts them
      detail::PairScan<kGravity, kPeriodic> k{gx(), gy(), scene.width, scene.height};
      k.gm = gravity_factor.data();
      k.rank = rank.data();
      k.scan(grains[i], i, grains.data(), cand_.data(), n, best, partner);
      return;
    }
    detail::PairScan<kGravity, kPeriodic> k{gx(), gy(), scene.width, scene.height};
    k.rank = rank.data();
    const typename detail::PairScan<kGravity, kPeriodic>::Scratch s{sj_.data(), sbb_.data(), sc2_.data(), saa_.data()};
    k.scan_gathered(grains[i], i, grains.data(), cand_.data(), n, s, best, partner);
  }

  // The one walk over neighbouring cells: f(cell) for the 3x3 block around
  // cell c (sx = sy = 0; rows bottom to top, cells left to right) or, after a
  // move into c in direction (sx, sy) (one of them zero), for the three cells
  // that just became adjacent; wrapped in a periodic domain, clipped at walls.
  template <typename F>
  [[gnu::always_inline]] void for_cells(std::uint32_t c, int sx, int sy, F&& f) const {
    const int cx = cell_x(c);
    const int cy = cell_y(c);
    if (sx == 0 && sy == 0) {  // passed as constants there: the branch folds once inlined
      for (int oy = -1; oy <= 1; ++oy) {
        int yy = cy + oy;
        if constexpr (kPeriodic) {
          yy = yy < 0 ? yy + ny : (yy >= ny ? yy - ny : yy);
        } else {
          if (yy < 0 || yy >= ny) continue;
        }
        for (int ox = -1; ox <= 1; ++ox) {
          int xx = cx + ox;
          if constexpr (kPeriodic) {
            xx = xx < 0 ? xx + nx : (xx >= nx ? xx - nx : xx);
          } else {
            if (xx < 0 || xx >= nx) continue;
          }
          f(cell_at(xx, yy));
        }
      }
      return;
    }
    for (int k = -1; k <= 1; ++k) {
      int xx = sx != 0 ? cx + sx : cx + k;
      int yy = sy != 0 ? cy + sy : cy + k;
      if constexpr (kPeriodic) {
        xx = xx < 0 ? xx + nx : (xx >= nx ? xx - nx : xx);
        yy = yy < 0 ? yy + ny : (yy >= ny ? yy - ny : yy);
      } else {
        if (xx < 0 || xx >= nx || yy < 0 || yy >= ny) continue;
      }
      f(cell_at(xx, yy));
    }
  }

  // Earliest pair event of grain i against the cells for_cells(sx, sy) walks:
  // their members gathered in walk order and scanned in one pass (resting
  // members, when there are any, taken as obstacles cell by cell). Forced
  // inline so that the walk costs what two hand-written loops cost.
  [[gnu::always_inline]] void scan_cells(std::uint32_t i, int sx, int sy, double& best, std::uint32_t& partner) {
    std::uint32_t n = 0;
    for_cells(grains[i].cell, sx, sy, [&](std::uint32_t cell) {
      n += cells.gather(cell, cand_.data() + n);
      if (sleeping > 0) scan_resting(i, cells.find(cell), best, partner);
    });
    scan_candidates(i, n, best, partner);
  }

  // Earliest pair event of grain i against all 9 neighbouring cells.
  void predict_pairs(std::uint32_t i) {
    double best = kInf;
    std::uint32_t partner = i;
    scan_cells(i, 0, 0, best, partner);
    Pending& e = pending[i];
    e.t_pair = best;
    e.partner = partner;
    e.partner_ncoll = grains[partner].ncoll;
  }

  // After grain i entered its cell moving in direction (sx, sy) (one of them
  // zero), scan only the three newly adjacent cells and keep the earlier of
  // those and the pending pair event.
  void predict_pairs_new_cells(std::uint32_t i, int sx, int sy) {
    double best = kInf;
    std::uint32_t partner = i;
    scan_cells(i, sx, sy, best, partner);
    Pending& e = pending[i];
    if (best < e.t_pair) {
      e.t_pair = best;
      e.partner = partner;
      e.partner_ncoll = grains[partner].ncoll;
    }
  }

  void predict_bound(std::uint32_t i) {
    const Grain& a = grains[i];
    const int cx = cell_x(a.cell);
    const int cy = cell_y(a.cell);
    const double xlo = x0 + cx * cell_w, xhi = xlo + cell_w;
    const double ylo = cy * cell_h, yhi = ylo + cell_h;
    double best = kInf;
    std::uint8_t kind = detail::kNoBound;
    auto consider = [&](double t, std::uint8_t k) {
      if (t < best) {
        best = t;
        kind = k;
      }
    };
    // Only the faces the grain moves or accelerates toward: first_hit is
    // kInf whenever w <= 0 and a <= 0 (moving away or along, never turned
    // back), and kInf never changes the best, so skipping them changes no bit.
    // Forced inline: left to the inliner it is outlined as the code around
    // it grows (3% more instructions on the chute).
    auto face = [&](double D, double w, double acc, std::uint8_t k) __attribute__((always_inline)) {
      if (w > 0.0 || (kGravity && acc > 0.0)) consider(first_hit_g<kGravity>(D, w, acc), k);
    };
    const double ax = kGravity ? gx() : 0.0, ay = kGravity ? gy() : 0.0;
    if (kPeriodic || cx < nx - 1) face(xhi - a.x, a.vx, ax, detail::kCrossXHi);
    if (kPeriodic || cx > 0) face(a.x - xlo, -a.vx, -ax, detail::kCrossXLo);
    if (kPeriodic || cy < ny - 1) face(yhi - a.y, a.vy, ay, detail::kCrossYHi);
    if (kPeriodic || cy > 0) face(a.y - ylo, -a.vy, -ay, detail::kCrossYLo);
    if constexpr (!kPeriodic) {
      const double half = 0.5 * scene.width;
      if (cx == nx - 1) face(half - a.r - a.x, a.vx, ax, detail::kWallRight);
      if (cx == 0) face(a.x - (a.r - half), -a.vx, -ax, detail::kWallLeft);
      if (cy == ny - 1) face(scene.height - a.r - a.y, a.vy, ay, detail::kCeiling);
      if (cy == 0) face(a.y - a.r, -a.vy, -ay, detail::kFloor);
    }
    Pending& e = pending[i];
    e.t_bound = a.t + best;
    e.bound = kind;
  }

  void reschedule(std::uint32_t i) {
    const Pending& e = pending[i];
    heap.update(i, std::min(e.t_pair, e.t_bound));
  }

  void predict_all(std::uint32_t i) {
    predict_pairs(i);
    predict_bound(i);
    reschedule(i);
  }

  // Collapse bookkeeping for grain i at shifted time t. Returns true when
  // the grain has had collapse_count rapid collisions in a row.
  bool note_collision(std::uint32_t i, double t) {
    if (t - t_last[i] < scene.collapse_dt) {
      if (streak[i] == 0) streak_start[i] = t_last[i];
      if (++streak[i] >= static_cast<std::uint32_t>(scene.collapse_count)) return true;
    } else {
      streak[i] = 0;
    }
    t_last[i] = t;
    return false;
  }

  void collapse_report(RunResult& res, std::uint32_t i, std::uint32_t j, double t);  // engine_reports_impl.hpp

  // Returns false on collapse.
  bool collide(std::uint32_t i, std::uint32_t j, double T, RunResult& res) {
    if (is_asleep(j)) return hit_resting(i, j, T, res);
    Grain& a = grains[i];
    Grain& b = grains[j];
    advance(a, T);
    advance(b, T);
    double dx = b.x - a.x, dy = b.y - a.y;
    wrap(dx, dy);
    const double d2 = dx * dx + dy * dy;
    // The impulse is k along (ux, uy): along d itself with k from
    // (v2 - v1).d / |d|^2 (unbiased rule), or along the unit normal q with
    // k from (v2 - v1).q (states written before it). vn2 = ((v2 - v1).q)^2,
    // negative (v2 - v1).q approaching.
    double ux, uy, s;
    if (impulse_rule == kImpulseUnbiased) {
      ux = dx;
      uy = dy;
      s = ((b.vx - a.vx) * dx + (b.vy - a.vy) * dy) / d2;
    } else {
      const double dist = std::sqrt(d2);
      ux = dx / dist;
      uy = dy / dist;
      s = (b.vx - a.vx) * ux + (b.vy - a.vy) * uy;
    }
    const double vn2 = impulse_rule == kImpulseUnbiased ? s * s * d2 : s * s;
    const double tabs = t_offset + T;
    double mu = scene.mu;
    if (scene.collapse_model == CollapseModel::kTC) {
      if (T - t_last[i] < scene.tc || T - t_last[j] < scene.tc) mu = 1.0;
    } else if (scene.collapse_model == CollapseModel::kThreshold) {
      const bool slow = impulse_rule == kImpulseUnbiased ? vn2 < scene.v_threshold * scene.v_threshold
                                                         : std::abs(s) < scene.v_threshold;
      if (slow) mu = 1.0;
    }
    if (mu != scene.mu) {  // rare, and predicted not taken without a collapse model
      ++counters.elastic_by_model;
      detail::neumaier_add(counters.energy_kept_by_model, kept_comp,
                           0.25 * (1.0 - scene.mu * scene.mu) * scene.mass * vn2);
    }
    const Vec2 v1b{a.vx, a.vy}, v2b{b.vx, b.vy};
    const double k = 0.5 * (1.0 + mu) * s;
    a.vx += k * ux;
    a.vy += k * uy;
    b.vx -= k * ux;
    b.vy -= k * uy;
    ++a.ncoll;
    ++b.ncoll;
    const double lost = 0.25 * (1.0 - mu * mu) * scene.mass * vn2;
    detail::neumaier_add(counters.energy_dissipated, dissipated_comp, lost);
    ++counters.collisions;
    if (observers.wants_pair()) {
      PairCollision rec;
      rec.time = tabs;
      rec.i = grain_id[i];
      rec.j = grain_id[j];
      rec.r1 = {a.x, a.y};
      rec.r2 = {b.x, b.y};
      rec.v1_before = v1b;
      rec.v2_before = v2b;
      rec.v1_after = {a.vx, a.vy};
      rec.v2_after = {b.vx, b.vy};
      const double dist = std::sqrt(d2);
      rec.q = {dx / dist, dy / dist};
      rec.distance = dist;
      rec.restitution = mu;
      rec.energy_lost = lost;
      observers.pair(rec);
    }
    const bool ci = note_collision(i, T);
    const bool cj = note_collision(j, T);
    predict_all(i);
    predict_all(j);
    if (!gravity_factor.empty()) rest_after_pair(i, j, T);
    if (ci || cj) {
      collapse_report(res, ci ? i : j, ci ? j : i, T);
      return false;
    }
    return true;
  }

  void cross(std::uint32_t i, std::uint8_t kind) {
    Grain& a = grains[i];
    advance(a, pending[i].t_bound);
    int cx = cell_x(a.cell);
    int cy = cell_y(a.cell);
    int sx = 0, sy = 0;
    switch (kind) {
      case detail::kCrossXHi:
        sx = 1;
        break;
      case detail::kCrossXLo:
        sx = -1;
        break;
      case detail::kCrossYHi:
        sy = 1;
        break;
      default:
        sy = -1;
        break;
    }
    cx += sx;
    cy += sy;
    if constexpr (kPeriodic) {
      if (cx == nx) {
        cx = 0;
        a.x -= scene.width;
      }
      if (cx < 0) {
        cx = nx - 1;
        a.x += scene.width;
      }
      if (cy == ny) {
        cy = 0;
        a.y -= scene.height;
      }
      if (cy < 0) {
        cy = ny - 1;
        a.y += scene.height;
      }
    }
    cell_remove(i, a.cell);
    cell_insert(i, cell_at(cx, cy));
    ++counters.cell_crossings;
    predict_pairs_new_cells(i, sx, sy);
    predict_bound(i);
    reschedule(i);
  }

  // Returns false when the grain is left resting on the wall (see resting()).
  bool wall(std::uint32_t i, std::uint8_t kind, RunResult& res) {
    Grain& a = grains[i];
    advance(a, pending[i].t_bound);
    const Vec2 vb{a.vx, a.vy};
    double ft = scene.mu_wall;
    Wall w = Wall::kLeft;
    switch (kind) {
      case detail::kWallLeft:
        w = Wall::kLeft;
        a.vx = std::abs(a.vx);
        a.vy *= ft;
        break;
      case detail::kWallRight:
        w = Wall::kRight;
        a.vx = -std::abs(a.vx);
        a.vy *= ft;
        break;
      case detail::kFloor:  // only when there is no sieve: a plain wall
        w = Wall::kFloor;
        a.vy = std::abs(a.vy);
        a.vx *= ft;
        break;
      default:  // ceiling: specular and elastic in the chute, the wall rule in a box
        w = Wall::kCeiling;
        a.vy = -std::abs(a.vy);
        if (scene.domain == DomainKind::kBox) {
          a.vx *= ft;
        } else {
          ft = 1.0;
        }
        break;
    }
    // The loss from the impulse: only the tangential component changes
    // (v_t -> ft v_t), so an elastic wall (ft = 1) loses exactly 0.
    const double vt = (kind == detail::kWallLeft || kind == detail::kWallRight) ? vb.y : vb.x;
    const double lost = 0.5 * scene.mass * (vt * vt - (ft * vt) * (ft * vt));
    detail::neumaier_add(counters.energy_dissipated, dissipated_comp, lost);
    ++counters.wall_collisions;
    ++a.ncoll;
    if (!gravity_factor.empty()) rest_face_rebound(i, kind);  // before the record: v_after is the final velocity
    if (observers.wants_wall()) {
      WallCollision rec;
      rec.time = t_offset + a.t;
      rec.id = grain_id[i];
      rec.wall = w;
      rec.r = {a.x, a.y};
      rec.v_before = vb;
      rec.v_after = {a.vx, a.vy};
      rec.restitution_t = ft;
      observers.wall(rec);
    }
    predict_all(i);
    if (!gravity_factor.empty() && try_sleep(i, a.t, true)) return true;
    return !resting(i, kind, res);
  }

  // A grain that meets a wall or the floor with exactly zero normal speed
  // while the body force pushes it into that face would be reflected at zero
  // speed forever at the same instant (a grain "resting" on a face, which
  // hard-disk dynamics cannot represent). Only constructed states reach it
  // (e.g. a monodisperse lattice at zero temperature on the floor of a box);
  // it stops the run like a collapse instead of hanging.
  bool resting(std::uint32_t i, std::uint8_t kind, RunResult& res) {
    if constexpr (!kGravity) {
      (void)i;
      (void)kind;
      (void)res;
      return false;
    } else {
      const Grain& a = grains[i];
      bool stuck = false;
      switch (kind) {
        case detail::kWallLeft:
          stuck = a.vx == 0.0 && gx() < 0.0;
          break;
        case detail::kWallRight:
          stuck = a.vx == 0.0 && gx() > 0.0;
          break;
        case detail::kFloor:
          stuck = a.vy == 0.0 && gy() < 0.0;
          break;
        case detail::kCeiling:
          stuck = a.vy == 0.0 && gy() > 0.0;
          break;
        default:
          break;
      }
      if (!stuck) return false;
      std::ostringstream os;
      os << "grain " << grain_id[i] << " rests on a " << (kind == detail::kFloor ? "floor" : "wall")
         << " at t = " << t_offset + a.t << " (zero normal speed with gravity pushing it into the face): event-driven "
         << "hard-disk dynamics cannot continue; give the initial state a temperature or a gap (" << scene.source
         << ")";
      res.reason = StopReason::kCollapse;
      res.message = os.str();
      res.collapse_grains = {grain_id[i]};
      res.collapse_rate = detail::kInf;
      return true;
    }
  }

  bool overlaps_any(double x, double y, double r, double T) const {
    const std::uint32_t c = cell_of(x, y);
    const int cx = cell_x(c);
    const int cy = cell_y(c);
    for (int yy = std::max(cy - 1, 0); yy <= std::min(cy + 1, ny - 1); ++yy) {
      for (int xx = std::max(cx - 1, 0); xx <= std::min(cx + 1, nx - 1); ++xx) {
        const std::uint32_t cb = cells.find(cell_at(xx, yy));
        for (std::uint32_t k = 0; k < cells.block_count(cb); ++k) {
          Vec2 rj, vj;
          const std::uint32_t j = cells.block_members(cb)[k];
          extrapolate(j, T, rj, vj);
          const double dx = rj.x - x, dy = rj.y - y, s = r + grains[j].r;
          if (dx * dx + dy * dy < s * s) return true;
        }
      }
    }
    return false;
  }

  bool sieve(std::uint32_t i, RunResult& res) {
    Grain& a = grains[i];
    const double T = pending[i].t_bound;
    advance(a, T);
    const Vec2 vb{a.vx, a.vy};
    const bool reflect = scene.p >= 1.0 || rng.uniform() < scene.p;
    if (reflect) {
      a.vy = std::abs(a.vy);
      ++a.ncoll;
      ++counters.sieve_reflections;
      if (!gravity_factor.empty()) rest_face_rebound(i, detail::kFloor);  // before the record, as for walls
      if (observers.wants_sieve()) {
        SieveEvent rec{t_offset + T, grain_id[i], SieveOutcome::kReflected, {a.x, a.y}, vb, {a.vx, a.vy}};
        observers.sieve(rec);
      }
      predict_all(i);
      if (!gravity_factor.empty() && try_sleep(i, T, true)) return true;
      return !resting(i, detail::kFloor, res);
    }
    ++counters.sieve_escapes;
    if (observers.wants_sieve()) {
      SieveEvent rec{t_offset + T, grain_id[i], SieveOutcome::kEscaped, {a.x, a.y}, vb, vb};
      observers.sieve(rec);
    }
    inject(i, T);
    return true;
  }

  // The documented placement rule (docs/scenes.md): new diameter; x uniform
  // in the chute and y uniform in the injection band [inject_height,
  // height - r], redrawn until the grain overlaps nothing, up to inject_tries.
  // When every draw overlaps, the grain waits outside the domain (place()).
  void inject(std::uint32_t i, double T) {
    Grain& a = grains[i];
    cell_remove(i, a.cell);
    double delta;
    do {
      delta = rng.normal();
    } while (std::abs(delta) > scene.delta_cut);
    a.r = 0.5 * (2.0 + scene.eps_d * delta);
    place(i, T);
  }

  // Places grain i (radius already drawn, in no cell) in the injection band,
  // or, when inject_tries draws all overlap, holds it outside the domain (at
  // rest one d_max below the floor, in no cell, with no pair event) until
  // T + inject_retry_delay(), when the run loop calls place() again.
  void place(std::uint32_t i, double T) {
    Grain& a = grains[i];
    const double r = a.r;
    const double half = 0.5 * scene.width;
    const double ylo = scene.inject_height, yhi = scene.height - r;
    std::uint32_t attempts = 0;
    double x = 0, y = ylo;
    bool placed = false;
    while (!placed && attempts < static_cast<std::uint32_t>(scene.inject_tries)) {
      ++attempts;
      x = -half + r + rng.uniform() * (scene.width - 2.0 * r);
      y = ylo + rng.uniform() * std::max(yhi - ylo, 0.0);
      placed = !overlaps_any(x, y, r, T);
    }
    const bool was_waiting = a.cell == detail::kParked;
    ++a.ncoll;
    a.t = T;
    t_last[i] = -kInf;
    streak[i] = 0;
    if (!placed) {
      ++counters.injection_waits;
      if (!was_waiting) ++waiting;
      a.cell = detail::kParked;
      a.y = -scene.d_max();
      a.vx = 0.0;
      a.vy = 0.0;
      Pending& e = pending[i];
      e.t_pair = kInf;
      e.partner = i;
      e.partner_ncoll = a.ncoll;
      e.t_bound = T + inject_retry_delay();
      e.bound = detail::kInjectWait;
      reschedule(i);
      return;
    }
    if (was_waiting) --waiting;
    a.x = x;
    a.y = y;
    a.vx = scene.inject_velocity.x;
    a.vy = scene.inject_velocity.y;
    cell_insert(i, cell_of(x, y));
    if (observers.wants_injection()) {
      Injection rec{t_offset + T, grain_id[i], {x, y}, {a.vx, a.vy}, r, scene.mass, attempts};
      observers.injection(rec);
    }
    predict_all(i);
  }

  void emit_sample(double T) {
    ++counters.samples;
    const Snapshot s = snapshot_at(T);
    const Sample view = s.view();
    observers.sample(view);
  }

  // Brings every grain to t_now and moves the clock origin there.
  void sync() {
    const double T = t_now;
    for (std::uint32_t k = 0; k < grains.size(); ++k) {
      Grain& a = grains[k];
      // a waiting grain stays where it is held, a resting one where it rests
      if (a.cell != detail::kParked && !is_asleep(k)) advance(a, T);
      a.t = 0.0;
    }
    for (double& t : rest_since) t -= T;  // +inf stays +inf
    for (auto& e : pending) {
      e.t_pair -= T;
      e.t_bound -= T;
    }
    for (double& t : t_last) t -= T;
    for (double& t : streak_start) t -= T;
    stall_t0 -= T;
    if (next_sample != kInf) next_sample -= T;
    t_offset += T;
    t_now = 0.0;
    ++counters.syncs;
    reorder_spatially();
    rebuild_heap();
  }

  static double cpu_now() { return static_cast<double>(std::clock()) / CLOCKS_PER_SEC; }

  // The checks made every kCheckEvery events (RunLimits). Returns false when
  // the run must stop (res filled in).
  bool check(const RunLimits& limits, double cpu0, RunResult& res) {
    if (limits.cpu_seconds < kInf && cpu_now() - cpu0 >= limits.cpu_seconds) {
      res.reason = StopReason::kCpuTime;
      return false;
    }
    if (counters.collisions != quiet_collisions) {
      quiet_collisions = counters.collisions;
      quiet_events = counters.events;
    } else if (limits.collisions > 0 && limits.max_events_without_collision > 0 &&
               counters.events - quiet_events >= limits.max_events_without_collision) {
      std::ostringstream os;
      os << "no pair collision in the last " << counters.events - quiet_events << " events (up to t = " << abs_time()
         << ", " << grains.size() << " grains): the collision limit may never be reached; bound the run by --time or "
         << "--events instead (" << scene.source << ")";
      res.reason = StopReason::kNoCollisions;
      res.message = os.str();
      return false;
    }
    const std::uint64_t window = std::max<std::uint64_t>(100'000, 100 * static_cast<std::uint64_t>(grains.size()));
    const std::uint64_t dv = velocity_changes() - stall_v0;
    if (dv < window) return true;
    const double dt = t_now - stall_t0;
    const double tau = dt / static_cast<double>(dv);
    // With resting grains a pile is meant to slow down until it rests.
    if (limits.stall_ratio > 0 && !scene.rest && stall_ref > 0 && tau < limits.stall_ratio * stall_ref) {
      stall_report(res, limits, dv, dt, tau);
      return false;
    }
    stall_ref = std::max(stall_ref, tau);
    stall_c0 = counters.collisions;
    stall_v0 = velocity_changes();
    stall_t0 = t_now;
    stall_ncoll0.resize(grains.size());
    for (std::size_t k = 0; k < grains.size(); ++k) stall_ncoll0[k] = grains[k].ncoll;
    return true;
  }

  void stall_report(RunResult& res, const RunLimits& limits, std::uint64_t dv, double dt,
                    double tau);  // engine_reports_impl.hpp

  // --- resting grains (Scene::rest): rest_impl.hpp ---------------------------
  static constexpr std::size_t kMaxCluster = 64;  // largest cluster falling asleep together
  std::vector<std::uint32_t> cluster_;            // scratch of try_sleep
  bool floor_closed() const;
  template <typename F>
  void for_neighbours(std::uint32_t i, F&& f) const;  // f(j) for every j != i in the 9 cells around i
  double obstacle_time(const Grain& a, std::uint32_t j, double before) const;
  void scan_resting(std::uint32_t i, std::uint32_t blk, double& best, std::uint32_t& partner) const;
  template <typename With>
  bool supported(std::uint32_t i, With&& with) const;
  bool grow_cluster(std::uint32_t i, double T, std::vector<std::uint32_t>& c);
  bool try_sleep(std::uint32_t i, double T, bool still = false);
  void fall_asleep(std::uint32_t i, double T);
  void wake(std::uint32_t j, double T);
  double rebound_speed(double out);
  void rest_face_rebound(std::uint32_t i, std::uint8_t kind);
  bool hit_resting(std::uint32_t i, std::uint32_t j, double T, RunResult& res);
  bool wedged(std::uint32_t i, std::uint32_t j, double qx, double qy) const;
  void emit_rest(std::uint32_t i, double T, bool asleep);
  void emit_obstacle_hit(std::uint32_t i, std::uint32_t j, double T, Vec2 v1b, Vec2 q, double dist, double restitution,
                         double lost);
  bool hit_wedge(std::uint32_t i, std::uint32_t j, double T, double qx, double qy, double s, double dist,
                 RunResult& res);
  void rest_after_pair(std::uint32_t i, std::uint32_t j, double T);
  bool stop_at_rest(const RunLimits& limits, double t_stop, RunResult& res) const;
};

#include "engine_reports_impl.hpp"
#include "rest_impl.hpp"

template <bool G, bool P, bool S>
RunResult Impl<G, P, S>::run(const RunLimits& limits) {
  RunResult res;
  size_scratch();
  const std::uint64_t c0 = counters.collisions, e0 = counters.events;
  const std::uint64_t cmax = limits.collisions ? c0 + limits.collisions : ~std::uint64_t{0};
  const std::uint64_t emax = limits.events ? e0 + limits.events : ~std::uint64_t{0};
  const double t_stop_abs = abs_time() + limits.duration;
  bool running = !grains.empty();
  if (grains.empty()) res.reason = StopReason::kEvents;
  if (running && limits.collisions > 0 && limits.max_events_without_collision > 0 &&
      grains.size() < 2) {  // provably none
    res.reason = StopReason::kNoCollisions;
    res.message = "a scene with " + std::to_string(grains.size()) +
                  " grain can have no pair collision: the collision "
                  "limit can never be reached; bound the run by --time or --events (" +
                  scene.source + ")";
    running = false;
  }
  const double cpu0 = limits.cpu_seconds < kInf ? cpu_now() : 0.0;
  // The checks fall on multiples of kCheckEvery (one at the current count if
  // it is one: checking twice at the same state changes nothing).
  next_check = (counters.events + kCheckEvery - 1) / kCheckEvery * kCheckEvery;
  std::uint64_t next_house = std::min(next_sync, next_check);
  while (running) {
    if (counters.collisions >= cmax) {
      res.reason = StopReason::kCollisions;
      break;
    }
    if (counters.events >= emax) {
      res.reason = StopReason::kEvents;
      break;
    }
    if (counters.events >= next_house) {  // one predictable branch per event for both
      if (counters.events >= next_sync) {
        sync();
        next_sync += scene.sync_every;
      }
      if (counters.events >= next_check) {
        next_check = (counters.events / kCheckEvery + 1) * kCheckEvery;
        if (!check(limits, cpu0, res)) break;
      }
      next_house = std::min(next_sync, next_check);
    }
    const auto top = heap.top();
    const double t_stop = t_stop_abs - t_offset;
    if (top.key == kInf && stop_at_rest(limits, t_stop, res)) break;
    if (top.key == kInf && t_stop == kInf) {  // nothing will ever happen again
      res.reason = StopReason::kEvents;
      res.message = "no further events: every grain is at rest";
      break;
    }
    if (next_sample <= top.key && next_sample <= t_stop) {
      emit_sample(next_sample);
      // Samples fall on absolute times k * interval: computed from k, never
      // accumulated, so they do not drift however long the run.
      const double k = std::round((t_offset + next_sample) / sample_interval);
      next_sample = (k + 1.0) * sample_interval - t_offset;
      continue;
    }
    if (t_stop < top.key) {
      t_now = std::max(t_now, t_stop);
      res.reason = StopReason::kTime;
      break;
    }
    const std::uint32_t i = top.id;
    Pending& e = pending[i];
    t_now = top.key;
    ++counters.events;
    if (e.t_pair <= e.t_bound) {
      const std::uint32_t j = e.partner;
      if (grains[j].ncoll != e.partner_ncoll) {  // the partner changed course: re-predict
        ++counters.stale_events;
        advance(grains[i], t_now);
        predict_pairs(i);
        reschedule(i);
        continue;
      }
      if (!collide(i, j, t_now, res)) break;
      continue;
    }
    const std::uint8_t kind = e.bound;
    if (kind <= detail::kCrossYHi) {
      cross(i, kind);
    } else if (kind == detail::kFloor) {
      if constexpr (S) {
        if (!sieve(i, res)) break;
      } else {
        if (!wall(i, kind, res)) break;
      }
    } else if (kind == detail::kNoBound) {
      throw std::logic_error("granular: a grain has no pending event (engine bug)");
    } else if (kind == detail::kInjectWait) {
      if constexpr (S) place(i, t_now);
    } else {
      if (!wall(i, kind, res)) break;
    }
  }
  res.collisions = counters.collisions - c0;
  res.events = counters.events - e0;
  res.time = abs_time();
  observers.run_end(res.time);
  return res;
}

}  // namespace

std::unique_ptr<EngineCore> make_core(const Scene& scene) {
  const bool grav = scene.has_gravity();
  const bool per = scene.domain == DomainKind::kPeriodic;
  const bool sv = scene.domain == DomainKind::kChute && scene.sieve;
  if (per) {
    if (grav) return std::make_unique<Impl<true, true, false>>();
    return std::make_unique<Impl<false, true, false>>();
  }
  if (grav) {
    if (sv) return std::make_unique<Impl<true, false, true>>();
    return std::make_unique<Impl<true, false, false>>();
  }
  if (sv) return std::make_unique<Impl<false, false, true>>();
  return std::make_unique<Impl<false, false, false>>();
}

}  // namespace granular
