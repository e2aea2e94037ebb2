// The kinematics layer (private): per-grain tracking between events, exact
// splitting of free flights at cell faces and window boundaries, branch-vector
// walks, and delivery of the pieces to the estimators that share one grid.
// See granular/estimators/kinematics.hpp for what the pieces mean.
#pragma once

#include <boost/histogram/axis/regular.hpp>

#include <algorithm>
#include <cstdint>
#include <limits>
#include <vector>

#include "granular/estimators/estimator.hpp"
#include "granular/estimators/grid.hpp"
#include "granular/estimators/kinematics.hpp"
#include "granular/scene.hpp"

namespace granular::estimators {

class Kinematics {
 public:
  Kinematics(const Scene& scene, const CommonConfig& config);

  // Same grid and windows: the estimator can share this layer.
  bool matches(const CommonConfig& config) const;
  void add(Estimator* member);
  std::uint32_t needs() const { return needs_; }
  std::uint32_t wants() const;  // EventMask of the engine events needed

  void attach(const Sample& state);
  // Starts loading the records of e's two grains (this layer's and its
  // members'); called by EstimatorSet before any layer handles e.
  void prefetch(const PairCollision& e) const;
  void pair(const PairCollision& e);
  void wall(const WallCollision& e);
  void sieve(const SieveEvent& e);
  void injection(const Injection& e);
  void rest(const RestChange& e);
  void sample(const Sample& s);
  void run_end(double time);

  bool active() const { return active_; }
  double now() const { return now_; }
  // Brings every grain to now (delivering its flight) and adds the observed
  // time up to now to every member; members then observe on from now.
  void commit();
  // The flights in progress (up to now) and the observed time of `member`'s
  // open segment, delivered to `member` into `out`; nothing else changes.
  void pending(const Estimator& member, Sums& out) const;
  // Delivers every grain's summed piece now (before a member is reset).
  void flush_all();
  // A member observes from `since` on (after a reset).
  void note_since(double since) { max_since_ = std::max(max_since_, since); }

 private:
  // 56 bytes: the state of one grain since its last event (every grain has
  // the scene's mass; a grain that escaped and is not yet re-injected has
  // r < 0).
  struct Track {
    double t = 0.0, x = 0.0, y = 0.0, vx = 0.0, vy = 0.0, r = -1.0;
    std::int32_t ix = 0, iy = 0;
    bool alive() const { return r >= 0.0; }
  };
  // A grain's stay in one cell and window, summed over its segments so far
  // (p.cell < 0: nothing pending).
  struct Acc {
    FlightPiece p;
    std::int64_t window = 0;
  };
  // 192 bytes aligned to a cache line: three lines per grain (unaligned,
  // most records would straddle four).
  struct alignas(64) Grain {
    Track track;
    Acc acc;
  };
  struct Cross {
    double s;           // time since the flight's start
    std::int32_t line;  // grid line index (unbounded in periodic domains)
    std::int8_t dir;
  };
  using Axis1 = boost::histogram::axis::regular<double, boost::use_default, boost::use_default,
                                                boost::histogram::axis::option::bitset<3>>;  // underflow | overflow
  using Circular = boost::histogram::axis::regular<double, boost::use_default, boost::use_default,
                                                   boost::histogram::axis::option::circular_t>;

  // Geometric cell indices of a position (-1 / n outside the grid).
  std::int32_t index_x(double x) const;
  std::int32_t index_y(double y) const;
  // A track standing at r with its cell indices (the rest default: a point
  // event's position when flights are not tracked).
  Track track_at(Vec2 r) const {
    Track g;
    g.x = r.x;
    g.y = r.y;
    g.ix = index_x(r.x);
    g.iy = index_y(r.y);
    return g;
  }
  static std::int32_t wrap(std::int32_t a, std::int32_t n) {
    const std::int32_t r = a % n;
    return r < 0 ? r + n : r;
  }
  std::int32_t flat_cell(std::int32_t ix, std::int32_t iy) const {  // -1 outside
    if (grid_.periodic_x) ix = wrap(ix, grid_.nx);
    if (grid_.periodic_y) iy = wrap(iy, grid_.ny);
    if (static_cast<std::uint32_t>(ix) >= static_cast<std::uint32_t>(grid_.nx) ||
        static_cast<std::uint32_t>(iy) >= static_cast<std::uint32_t>(grid_.ny)) {
      return -1;
    }
    return iy * grid_.nx + ix;
  }
  std::int32_t flat_xface(std::int32_t line, std::int32_t iy) const;  // -1 outside
  std::int32_t flat_yface(std::int32_t ix, std::int32_t line) const;  // -1 outside

  // Walks grain g's flight from g.t to t_end; delivers the pieces to `sink`
  // (one Flight per window) and writes the state at t_end to `end`.
  template <class Sink>
  void walk(const Track& g, std::uint32_t id, double t_end, Track& end, Sink&& sink) const;
  void axis_crossings(double p0, double v, double g, double s_lo, double s_hi, std::int32_t idx, double origin,
                      double h, double inv_h, std::vector<Cross>& out) const;
  void advance(std::uint32_t id, double t);  // walk + sum / deliver + update
  void aggregate(std::uint32_t id, std::int64_t window, const FlightPiece& p);
  void flush(std::uint32_t id);         // deliver grain id's summed piece
  void snap(Track& g, Vec2 r) const;    // adopt the engine's position if in the same cell
  void deliver(const Flight& f) const;  // to every member that needs flights
  void deliver_to(Estimator& member, const Flight& f, Sums& out) const;  // clipped at member.since_
  void pair_only(const PairCollision& e, double m1, double m2);          // to pair_members_ (no split)
  void branch(const PairCollision& e, Vec2 r1, std::int32_t ix1, std::int32_t iy1, Vec2 r2, std::int32_t ix2,
              std::int32_t iy2, double m1, double m2);
  void point(PointKind kind, double time, std::uint32_t id, const Track& g, Vec2 v_before, Vec2 v_after);

  Scene scene_;
  CommonConfig config_;
  Grid grid_;
  double hx_, hy_, inv_hx_ = 1.0, inv_hy_ = 1.0;
  Vec2 g_;
  bool track_ = false;  // flights are needed: grains are tracked
  std::uint32_t needs_ = 0;
  std::vector<Estimator*> members_, flight_members_, branch_members_, point_members_, sample_members_;
  std::vector<Estimator*> pair_members_;  // kNeedPairs without kNeedBranches: the collision, not its split
  std::vector<Grain> grains_;
  // 1 for a grain at rest (walked with velocity 0 and no gravity); empty
  // while no grain has rested (rest.enabled = false: never).
  std::vector<std::uint8_t> asleep_;
  Vec2 gravity_of(std::uint32_t id) const { return asleep_.empty() || asleep_[id] == 0 ? g_ : Vec2{}; }
  bool energy_flux_ = false;                                     // compute FlightPiece::ikev
  double max_since_ = -std::numeric_limits<double>::infinity();  // latest member reset
  bool active_ = false;
  double now_ = 0.0;
  double mass_ = 1.0;
  // The window of the latest event time: [win_lo_, win_hi_) is window win_k_.
  std::int64_t win_k_ = 0;
  double win_lo_ = 0.0, win_hi_ = -1.0;
  void set_now(double t);
  Axis1 ax_, ay_;
  Circular cx_, cy_;
  // Scratch buffers (reused; walks never allocate after warm-up).
  mutable std::vector<Cross> xs_, ys_;
  mutable std::vector<FlightPiece> pieces_;
  mutable FlightPiece one_piece_[1];  // the fast path's single piece
  mutable std::vector<FaceCrossing> crossings_;
  mutable std::vector<FlightPiece> clip_pieces_;
  mutable std::vector<FaceCrossing> clip_crossings_;
  std::vector<BranchPiece> bpieces_;
  std::vector<FaceCrossing> bcross_;
};

}  // namespace granular::estimators
