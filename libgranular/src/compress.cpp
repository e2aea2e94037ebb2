// granular — Lubachevsky–Stillinger growth (init.kind = "compress").
//
// An event-driven simulation of elastic hard disks whose diameters grow
// linearly in time, D_i(t) = s(t) D_i with s(t) = s_base + g t, as in the
// packing code of Skoge, Donev, Stillinger & Torquato (PRE 74, 041127, 2006):
//
// * Contact of i and j: |r_ij + v_ij tau| = (R_i + R_j)(s + g tau), a
//   quadratic in tau solved without cancellation.
// * Collision rule: the normal relative velocity is reflected in the frame of
//   the growing surfaces, u' = 2 sigma' - u (u = (v_j - v_i).n, sigma' =
//   (R_i + R_j) g the rate at which the contact distance grows), so that the
//   pair separates faster than it grows; equal masses share the impulse.
// * Walls: the same in one coordinate, v_n' = -v_n - 2 R_i g.
// * Every cycle of 10 N events all grains are brought to the current time,
//   the reduced pressure of the cycle is computed from the collision virial,
//   the velocities are rescaled to <|v|^2> = 1 (the growth pumps energy in),
//   the clock origin is moved to now and every event is predicted again.
// * The growth rate g = gamma / D_mean: a grain of the mean diameter grows at
//   dD/dt = gamma (init.growth_rate) in units of the rms speed, which the
//   rescaling holds at 1.
//
// One pending event per grain (its earliest pair contact, wall hit or cell
// crossing) in a heap with lazy deletion; a pair event whose partner has
// collided since it was predicted is stale and is predicted again when it
// surfaces (as in the engine: docs/architecture.md). Cells are at least one
// final largest diameter wide, so the 9 neighbouring cells hold every
// possible partner at every s <= 1.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <ctime>
#include <limits>
#include <numbers>
#include <queue>
#include <sstream>
#include <string>
#include <vector>

#include "compress_detail.hpp"
#include "granular/compress.hpp"

namespace granular {
namespace detail {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

enum class Kind : std::uint8_t { kNone, kPair, kCell, kWall };

struct Disk {
  double x = 0, y = 0, vx = 0, vy = 0;
  double t = 0;             // local time of (x, y), since the cycle's origin
  double R = 1;             // final radius; the radius now is R s(t)
  std::uint32_t count = 0;  // velocity changes so far (pair predictions against it go stale)
  int cx = 0, cy = 0;       // cell
};

struct Next {
  double t = kInf;
  Kind kind = Kind::kNone;
  std::uint32_t partner = 0;  // kPair
  std::uint32_t pcount = 0;   // kPair: the partner's count at prediction time
  int dir = 0;                // kCell: 0 +x, 1 -x, 2 +y, 3 -y; kWall: 0 right, 1 left, 2 top, 3 bottom
};

struct Entry {
  double t;
  std::uint32_t i;
  std::uint32_t version;
  bool operator>(const Entry& o) const { return t > o.t || (t == o.t && i > o.i); }
};

std::string fmt4(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4f", v);
  return buf;
}

std::string fmtg(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.3g", v);
  return buf;
}

class Grower {
 public:
  Grower(const Scene& s, Rng& rng, const std::vector<double>& radii) : s_(s), rng_(rng) {
    const std::size_t n = radii.size();
    d_.resize(n);
    double area = 0, dsum = 0, rmax = 0;
    for (std::size_t i = 0; i < n; ++i) {
      d_[i].R = radii[i];
      area += std::numbers::pi * radii[i] * radii[i];
      dsum += 2 * radii[i];
      rmax = std::max(rmax, radii[i]);
    }
    periodic_ = s.domain == DomainKind::kPeriodic;
    lattice_start_ = s.init_start == InitStart::kLattice;
    xlo_ = -0.5 * s.width;
    lx_ = s.width;
    ly_ = s.domain == DomainKind::kChute ? area / (s.init_packing_fraction * s.width) : s.height;
    if (s.domain == DomainKind::kChute && ly_ > s.height) {
      std::ostringstream os;
      os << s.source << ": init.packing_fraction = " << s.init_packing_fraction
         << ": the drawn grains fill the chute to h = " << ly_ << " > domain.height = " << s.height
         << " (lower grains.count or raise the packing fraction)";
      throw SceneError(os.str());
    }
    target_ = area / (lx_ * ly_);
    g_ = s.init_growth_rate / (n > 0 ? dsum / static_cast<double>(n) : 2.0);
    const double dmax = 2 * rmax;
    nx_ = std::max(1, static_cast<int>(std::floor(lx_ / dmax)));
    ny_ = std::max(1, static_cast<int>(std::floor(ly_ / dmax)));
    cw_ = lx_ / nx_;
    ch_ = ly_ / ny_;
    next_.resize(n);
    version_.assign(n, 0);
  }

  CompressResult run() {
    CompressResult out;
    CompressReport& rep = out.report;
    rep.target_packing_fraction = target_;
    rep.region_height = ly_;
    rep.growth_rate = s_.init_growth_rate;
    const std::size_t n = d_.size();
    if (lattice_start_) {
      place_lattice();
    } else {
      place_dilute();
    }
    rep.initial_packing_fraction = s_base_ * s_base_ * target_;
    draw_velocities(1.0, true);
    const std::uint64_t cycle_len = 10 * static_cast<std::uint64_t>(std::max<std::size_t>(n, 1));
    const std::uint64_t max_events = s_.init_max_events;
    // Not measured until a cycle of at least N events has been seen.
    double z = std::numeric_limits<double>::quiet_NaN(), z_err = z;
    start_cycle();
    for (;;) {
      const double t_end = (1.0 - s_base_) / g_;
      // The earliest valid event.
      while (!heap_.empty() && heap_.top().version != version_[heap_.top().i]) heap_.pop();
      const double t_next = heap_.empty() ? kInf : heap_.top().t;
      if (t_next >= t_end) {
        advance_all(t_end);
        if (cycle_events_ >= n && t_end > 0) {
          z = pressure(t_end);
          z_err = z_err_;
        }
        s_base_ = 1.0;
        rep.outcome = CompressOutcome::kReached;
        break;
      }
      if (events_ >= max_events) {
        advance_all(now_);
        if (cycle_events_ >= n && now_ > 0) {
          z = pressure(now_);
          z_err = z_err_;
        }
        s_base_ += g_ * now_;
        rep.outcome = CompressOutcome::kEventLimit;
        break;
      }
      const Entry e = heap_.top();
      heap_.pop();
      ++events_;
      ++cycle_events_;
      now_ = e.t;
      process(e.i);
      if (cycle_events_ >= cycle_len) {
        advance_all(now_);
        z = pressure(now_);
        z_err = z_err_;
        s_base_ += g_ * now_;
        ++rep.cycles;
        if (!(z < kJamPressure)) {
          rep.outcome = CompressOutcome::kJammed;
          break;
        }
        rescale();
        start_cycle();
      }
    }
    rep.packing_fraction = rep.outcome == CompressOutcome::kReached ? target_ : s_base_ * s_base_ * target_;
    rep.reduced_pressure = z;
    rep.reduced_pressure_err = z_err;
    rep.events = events_;
    rep.collisions = collisions_;
    rep.message = message(rep);
    // The state: every grain at the common time now_, wrapped into the domain.
    const double scale = rep.outcome == CompressOutcome::kReached ? 1.0 : s_base_;
    draw_velocities(s_.init_temperature / s_.mass, false);
    out.grains.resize(n);
    for (std::size_t i = 0; i < n; ++i) {
      Disk& a = d_[i];
      double x = a.x, y = a.y;
      if (periodic_) {
        x -= lx_ * std::floor((x - xlo_) / lx_);
        y -= ly_ * std::floor(y / ly_);
        if (x >= xlo_ + lx_) x = xlo_;
        if (y >= ly_) y = 0.0;
      }
      out.grains[i] = GrainState{{x, y}, {a.vx, a.vy}, 2.0 * a.R * scale};
    }
    return out;
  }

 private:
  // --- the dilute start ---------------------------------------------------------

  // Random sequential addition at packing fraction min(0.3, target / 2)
  // (far below its jamming ~0.55), every radius scaled by s0; a failed grain
  // (1000 tries) restarts the placement at a lower fraction.
  void place_dilute() {
    double phi0 = std::min(0.3, 0.5 * target_);
    for (int attempt = 0;; ++attempt) {
      s_base_ = std::sqrt(phi0 / target_);
      if (try_place()) return;
      if (attempt >= 30) {
        throw SceneError(s_.source +
                         ": init.kind = \"compress\": random sequential addition failed at packing fraction " +
                         fmtg(phi0));
      }
      phi0 *= 0.8;
    }
  }

  // A triangular lattice over the growth region, of near-equilateral cells
  // (an even number of rows in a periodic domain so the row offsets tile it),
  // N of its sites chosen at random; every radius scaled by the largest s0
  // (< 1) at which no two grains, and no grain and wall, touch.
  void place_lattice() {
    const std::size_t n = d_.size();
    int ncol = std::max(
        1, static_cast<int>(std::lround(std::sqrt(static_cast<double>(n) * (std::sqrt(3.0) / 2.0) * lx_ / ly_))));
    int nrow = static_cast<int>((n + static_cast<std::size_t>(ncol) - 1) / static_cast<std::size_t>(ncol));
    if (periodic_ && nrow % 2) ++nrow;
    ncol = static_cast<int>((n + static_cast<std::size_t>(nrow) - 1) / static_cast<std::size_t>(nrow));
    const double ax = lx_ / ncol, ay = ly_ / nrow;
    double dmax = 0;
    for (const auto& a : d_) dmax = std::max(dmax, 2 * a.R);
    double room = std::min(nrow > 1 ? std::hypot(0.5 * ax, ay) : kInf, ncol > 1 || periodic_ ? ax : kInf);
    if (!periodic_) room = std::min({room, 0.5 * ax, ay});
    s_base_ = std::min(1.0, 0.999 * room / dmax);
    std::vector<std::uint32_t> site(static_cast<std::size_t>(ncol) * static_cast<std::size_t>(nrow));
    for (std::uint32_t k = 0; k < site.size(); ++k) site[k] = k;
    for (std::size_t k = site.size() - 1; k > 0; --k) {  // Fisher-Yates
      const std::size_t m = static_cast<std::size_t>(rng_.uniform() * static_cast<double>(k + 1));
      std::swap(site[k], site[std::min(m, k)]);
    }
    cells_.assign(static_cast<std::size_t>(nx_) * static_cast<std::size_t>(ny_), {});
    for (std::uint32_t i = 0; i < n; ++i) {
      const int row = static_cast<int>(site[i] / static_cast<std::uint32_t>(ncol));
      const int col = static_cast<int>(site[i] % static_cast<std::uint32_t>(ncol));
      Disk& a = d_[i];
      a.x = xlo_ + (col + 0.25 + 0.5 * (row % 2)) * ax;
      a.y = (row + 0.5) * ay;
      a.t = 0;
      set_cell(a);
      cells_[cell_index(a)].push_back(i);
    }
  }

  bool try_place() {
    cells_.assign(static_cast<std::size_t>(nx_) * static_cast<std::size_t>(ny_), {});
    for (std::uint32_t i = 0; i < d_.size(); ++i) {
      Disk& a = d_[i];
      const double r = a.R * s_base_;
      bool ok = false;
      for (int tries = 0; tries < 1000 && !ok; ++tries) {
        const double x = periodic_ ? xlo_ + rng_.uniform() * lx_ : xlo_ + r + rng_.uniform() * (lx_ - 2 * r);
        const double y = periodic_ ? rng_.uniform() * ly_ : r + rng_.uniform() * (ly_ - 2 * r);
        a.x = x;
        a.y = y;
        a.t = 0;
        a.vx = a.vy = 0;
        set_cell(a);
        ok = true;
        for_neighbours(a, [&](std::uint32_t j) {
          const Disk& b = d_[j];
          double dx = b.x - x, dy = b.y - y;
          image(dx, dy);
          const double sg = r + b.R * s_base_;
          if (dx * dx + dy * dy <= sg * sg) ok = false;
        });
      }
      if (!ok) return false;
      cells_[cell_index(a)].push_back(i);
    }
    return true;
  }

  // Gaussian velocities with zero mean (when n > 1), scaled to <|v|^2> = 2 kT / m:
  // rms = true: <|v|^2> = 1 exactly (the growth's units); false: kT/m = var
  // (Gaussian of that variance per component, as the engine's other starts).
  void draw_velocities(double var, bool rms) {
    const std::size_t n = d_.size();
    if (!rms && !(var > 0)) {
      for (auto& a : d_) a.vx = a.vy = 0;
      return;
    }
    const double sd = rms ? 1.0 : std::sqrt(var);
    double mx = 0, my = 0;
    for (auto& a : d_) {
      a.vx = sd * rng_.normal();
      a.vy = sd * rng_.normal();
      mx += a.vx;
      my += a.vy;
    }
    if (n > 1) {
      mx /= static_cast<double>(n);
      my /= static_cast<double>(n);
      for (auto& a : d_) {
        a.vx -= mx;
        a.vy -= my;
      }
    }
    if (rms) {
      double v2 = 0;
      for (const auto& a : d_) v2 += a.vx * a.vx + a.vy * a.vy;
      if (v2 > 0) {
        const double f = std::sqrt(static_cast<double>(n) / v2);
        for (auto& a : d_) {
          a.vx *= f;
          a.vy *= f;
        }
      }
    }
  }

  // --- cells -----------------------------------------------------------------------

  void set_cell(Disk& a) const {
    a.cx = std::clamp(static_cast<int>(std::floor((a.x - xlo_) / cw_)), 0, nx_ - 1);
    a.cy = std::clamp(static_cast<int>(std::floor(a.y / ch_)), 0, ny_ - 1);
  }
  std::size_t cell_index(const Disk& a) const {
    return static_cast<std::size_t>(a.cy) * static_cast<std::size_t>(nx_) + static_cast<std::size_t>(a.cx);
  }
  void image(double& dx, double& dy) const {
    if (periodic_) {
      dx -= lx_ * std::round(dx / lx_);
      dy -= ly_ * std::round(dy / ly_);
    }
  }
  template <typename F>
  void for_neighbours(const Disk& a, F&& f) const {
    for (int oy = -1; oy <= 1; ++oy) {
      int yy = a.cy + oy;
      if (periodic_) {
        yy = (yy + ny_) % ny_;
      } else if (yy < 0 || yy >= ny_) {
        continue;
      }
      for (int ox = -1; ox <= 1; ++ox) {
        int xx = a.cx + ox;
        if (periodic_) {
          xx = (xx + nx_) % nx_;
        } else if (xx < 0 || xx >= nx_) {
          continue;
        }
        for (std::uint32_t j :
             cells_[static_cast<std::size_t>(yy) * static_cast<std::size_t>(nx_) + static_cast<std::size_t>(xx)])
          f(j);
      }
    }
  }
  void cell_remove(std::uint32_t i) {
    auto& v = cells_[cell_index(d_[i])];
    for (std::size_t k = 0; k < v.size(); ++k) {
      if (v[k] == i) {
        v[k] = v.back();
        v.pop_back();
        return;
      }
    }
  }

  // --- time ------------------------------------------------------------------------

  double s_at(double t) const { return s_base_ + g_ * t; }
  void advance(Disk& a, double t) const {
    const double dt = t - a.t;
    a.x += a.vx * dt;
    a.y += a.vy * dt;
    a.t = t;
  }
  void advance_all(double t) {
    for (auto& a : d_) advance(a, t);
  }

  // Reduced pressure of the cycle that ends at local time t (the cycle began at 0).
  double pressure(double t) {
    double e = 0;
    for (const auto& a : d_) e += 0.5 * (a.vx * a.vx + a.vy * a.vy);
    e /= static_cast<double>(d_.size());
    if (!(t > 0) || !(e > 0)) {
      z_err_ = kInf;
      return kInf;
    }
    const double f = 1.0 / (2.0 * static_cast<double>(d_.size()) * e * t);
    z_err_ = std::sqrt(virial2_) * f;
    return 1.0 + virial_ * f;
  }

  void rescale() {
    double v2 = 0;
    for (const auto& a : d_) v2 += a.vx * a.vx + a.vy * a.vy;
    if (!(v2 > 0)) return;
    const double f = std::sqrt(static_cast<double>(d_.size()) / v2);
    for (auto& a : d_) {
      a.vx *= f;
      a.vy *= f;
    }
  }

  // A new cycle: clock origin at now, every grain synchronised, every event predicted.
  void start_cycle() {
    for (auto& a : d_) a.t = 0;
    now_ = 0;
    virial_ = 0;
    virial2_ = 0;
    cycle_events_ = 0;
    heap_ = {};
    for (std::uint32_t i = 0; i < d_.size(); ++i) predict(i);
  }

  // --- prediction ----------------------------------------------------------------------

  // The earliest event of grain i (which is at time now_).
  void predict(std::uint32_t i) {
    const Disk& a = d_[i];
    Next best;
    const double sn = s_at(now_);
    // Cell crossings (in a walled domain the outer faces are walls, below).
    auto face = [&](double dist, double v, int dir) {
      const double t = now_ + std::max(0.0, dist / v);
      if (t < best.t) best = Next{t, Kind::kCell, 0, 0, dir};
    };
    if (a.vx > 0 && (periodic_ || a.cx < nx_ - 1)) face(xlo_ + (a.cx + 1) * cw_ - a.x, a.vx, 0);
    if (a.vx < 0 && (periodic_ || a.cx > 0)) face(xlo_ + a.cx * cw_ - a.x, a.vx, 1);
    if (a.vy > 0 && (periodic_ || a.cy < ny_ - 1)) face((a.cy + 1) * ch_ - a.y, a.vy, 2);
    if (a.vy < 0 && (periodic_ || a.cy > 0)) face(a.cy * ch_ - a.y, a.vy, 3);
    // Walls: the centre meets x = xhi - R s(t) when the closing speed v + R g is positive.
    if (!periodic_) {
      const double rg = a.R * g_, rs = a.R * sn;
      auto wall = [&](double gap, double closing, int dir) {
        if (!(closing > 0)) return;
        const double t = now_ + (gap > 0 ? gap / closing : 0.0);
        if (t < best.t) best = Next{t, Kind::kWall, 0, 0, dir};
      };
      wall(xlo_ + lx_ - rs - a.x, a.vx + rg, 0);
      wall(a.x - xlo_ - rs, -a.vx + rg, 1);
      wall(ly_ - rs - a.y, a.vy + rg, 2);
      wall(a.y - rs, -a.vy + rg, 3);
    }
    // Pairs.
    for_neighbours(a, [&](std::uint32_t j) {
      if (j == i) return;
      const Disk& b = d_[j];
      const double bt = now_ - b.t;
      double dx = b.x + b.vx * bt - a.x, dy = b.y + b.vy * bt - a.y;
      image(dx, dy);
      const double dvx = b.vx - a.vx, dvy = b.vy - a.vy;
      const double sr = a.R + b.R;
      const double A = sr * sn, B = sr * g_;
      const double qa = dvx * dvx + dvy * dvy - B * B;
      const double qb = dx * dvx + dy * dvy - A * B;
      const double qc = dx * dx + dy * dy - A * A;
      double tau;
      if (qc <= 0) {
        if (!(qb < 0)) return;  // overlapping by rounding and separating faster than growing
        tau = 0;
      } else {
        const double disc = qb * qb - qa * qc;
        if (qb < 0) {
          if (disc < 0) return;
          tau = qc / (-qb + std::sqrt(disc));
        } else if (qa < 0) {
          tau = (qb + std::sqrt(disc)) / (-qa);  // growth outruns the separation
        } else {
          return;
        }
      }
      const double t = now_ + tau;
      if (t < best.t) best = Next{t, Kind::kPair, j, b.count, 0};
    });
    next_[i] = best;
    ++version_[i];
    if (best.t < kInf) heap_.push(Entry{best.t, i, version_[i]});
  }

  // --- events -----------------------------------------------------------------------

  void process(std::uint32_t i) {
    const Next e = next_[i];
    Disk& a = d_[i];
    switch (e.kind) {
      case Kind::kNone:
        return;
      case Kind::kPair: {
        Disk& b = d_[e.partner];
        advance(a, now_);
        if (b.count != e.pcount) {  // the partner moved on: predict again
          predict(i);
          return;
        }
        advance(b, now_);
        collide(i, e.partner);
        return;
      }
      case Kind::kCell: {
        advance(a, now_);
        cell_remove(i);
        switch (e.dir) {
          case 0:
            if (++a.cx == nx_) {
              a.cx = 0;
              a.x -= lx_;
            }
            break;
          case 1:
            if (--a.cx < 0) {
              a.cx = nx_ - 1;
              a.x += lx_;
            }
            break;
          case 2:
            if (++a.cy == ny_) {
              a.cy = 0;
              a.y -= ly_;
            }
            break;
          default:
            if (--a.cy < 0) {
              a.cy = ny_ - 1;
              a.y += ly_;
            }
            break;
        }
        cells_[cell_index(a)].push_back(i);
        predict(i);
        return;
      }
      case Kind::kWall: {
        advance(a, now_);
        const double rg2 = 2 * a.R * g_;
        switch (e.dir) {
          case 0:
            a.vx = -a.vx - rg2;
            break;
          case 1:
            a.vx = -a.vx + rg2;
            break;
          case 2:
            a.vy = -a.vy - rg2;
            break;
          default:
            a.vy = -a.vy + rg2;
            break;
        }
        ++a.count;
        predict(i);
        return;
      }
    }
  }

  void collide(std::uint32_t i, std::uint32_t j) {
    Disk& a = d_[i];
    Disk& b = d_[j];
    double dx = b.x - a.x, dy = b.y - a.y;
    image(dx, dy);
    const double dist = std::sqrt(dx * dx + dy * dy);
    const double nx = dx / dist, ny = dy / dist;
    const double u = (b.vx - a.vx) * nx + (b.vy - a.vy) * ny;  // < 0: approaching
    const double grow = (a.R + b.R) * g_;                      // d(contact distance)/dt
    const double delta = grow - u;
    if (delta > 0) {
      a.vx -= delta * nx;
      a.vy -= delta * ny;
      b.vx += delta * nx;
      b.vy += delta * ny;
    }
    // The elastic part of the impulse (the growth part is excluded, as in Skoge et al.'s code).
    virial_ += -u * dist;
    virial2_ += u * u * dist * dist;
    ++a.count;
    ++b.count;
    ++collisions_;
    predict(i);
    predict(j);
  }

  std::string message(const CompressReport& r) const {
    if (r.outcome == CompressOutcome::kReached) return {};
    std::ostringstream os;
    const std::string target = s_.init_packing_fraction > 0
                                   ? "init.packing_fraction = " + fmtg(s_.init_packing_fraction)
                                   : "the fraction grains.count = " + std::to_string(s_.grains) + " fills the domain";
    if (r.outcome == CompressOutcome::kJammed) {
      os << s_.source << ": init.kind = \"compress\": the grains jammed at packing fraction "
         << fmt4(r.packing_fraction) << " (reduced pressure " << fmtg(r.reduced_pressure) << " after " << r.events
         << " events), below the target " << fmt4(r.target_packing_fraction) << " (" << target
         << "): ask for less, or lower init.growth_rate = " << fmtg(s_.init_growth_rate) << " so the packing can order";
    } else {
      os << s_.source << ": init.max_events = " << s_.init_max_events << ": the growth stopped at packing fraction "
         << fmt4(r.packing_fraction) << " of the target " << fmt4(r.target_packing_fraction) << " (" << target
         << "; reduced pressure " << fmtg(r.reduced_pressure)
         << "): raise init.max_events, or init.growth_rate = " << fmtg(s_.init_growth_rate)
         << " (faster growth takes fewer events)";
    }
    return os.str();
  }

  const Scene& s_;
  Rng& rng_;
  std::vector<Disk> d_;
  std::vector<Next> next_;
  std::vector<std::uint32_t> version_;
  std::vector<std::vector<std::uint32_t>> cells_;
  std::priority_queue<Entry, std::vector<Entry>, std::greater<Entry>> heap_;
  bool periodic_ = false;
  bool lattice_start_ = false;
  double xlo_ = 0, lx_ = 0, ly_ = 0;
  int nx_ = 1, ny_ = 1;
  double cw_ = 1, ch_ = 1;
  double target_ = 0;   // final packing fraction
  double g_ = 0;        // ds/dt
  double s_base_ = 1;   // s at the cycle's origin
  double now_ = 0;      // local time
  double virial_ = 0;   // sum of sigma_ij |u_n| over the cycle's collisions
  double virial2_ = 0;  // sum of their squares
  double z_err_ = 0;    // error of the last pressure()
  std::uint64_t events_ = 0, collisions_ = 0, cycle_events_ = 0;
};

// The diameter rule (the same draw as the engine's lattice and random starts).
double draw_radius(const Scene& s, Rng& rng) {
  double delta;
  do {
    delta = rng.normal();
  } while (std::abs(delta) > s.delta_cut);
  return 0.5 * (2.0 + s.eps_d * delta);
}

}  // namespace

CompressResult compress(const Scene& scene, Rng& rng, const std::vector<double>* diameters) {
  validate(scene);
  if (scene.domain == DomainKind::kChute && !(scene.init_packing_fraction > 0)) {
    throw SceneError(scene.source + ": init.packing_fraction = 0: must be given (> 0) for a chute");
  }
  std::vector<double> radii;
  if (diameters == nullptr) {
    radii.resize(static_cast<std::size_t>(scene.grains));
    for (auto& r : radii) r = draw_radius(scene, rng);
  } else {
    if (diameters->empty()) throw SceneError(scene.source + ": compress_state: no diameters given");
    radii.reserve(diameters->size());
    for (std::size_t i = 0; i < diameters->size(); ++i) {
      const double d = (*diameters)[i];
      if (!(d > 0) || d > scene.d_max() * (1 + 1e-12)) {
        std::ostringstream os;
        os << scene.source << ": compress_state: diameter " << i << " = " << d
           << " outside (0, d_max = " << scene.d_max() << "]";
        throw SceneError(os.str());
      }
      radii.push_back(0.5 * d);
    }
  }
  const std::clock_t c0 = std::clock();
  Grower grower(scene, rng, radii);
  CompressResult out = grower.run();
  out.report.cpu_seconds = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
  return out;
}

}  // namespace detail

CompressResult compress_state(const Scene& scene) {
  detail::Rng rng(scene.seed);
  return detail::compress(scene, rng, nullptr);
}

CompressResult compress_state(const Scene& scene, const std::vector<double>& diameters) {
  detail::Rng rng(scene.seed);
  return detail::compress(scene, rng, &diameters);
}

const char* compress_outcome_name(CompressOutcome outcome) {
  switch (outcome) {
    case CompressOutcome::kReached:
      return "reached";
    case CompressOutcome::kJammed:
      return "jammed";
    case CompressOutcome::kEventLimit:
      return "event_limit";
  }
  return "unknown";
}

}  // namespace granular
