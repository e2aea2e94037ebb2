// granular — the engine's private state, shared by the scene-specialised
// implementations (engine.cpp) and the checkpoint writer (checkpoint.cpp).
#pragma once

#include <algorithm>
#include <cstdint>
#include <limits>
#include <vector>

#include "granular/engine.hpp"
#include "rng.hpp"

namespace granular {

namespace detail {

inline constexpr double kInf = std::numeric_limits<double>::infinity();

// The hot per-grain record: one cache line.
struct Grain {
  double x = 0, y = 0;    // position at local time t
  double vx = 0, vy = 0;  // velocity at local time t
  double t = 0;           // local time (shifted clock, see EngineCore::t_offset)
  double r = 1;           // radius
  std::uint32_t cell = 0;
  std::uint32_t ncoll = 0;  // bumped on every velocity change: invalidates partners' predictions
};
static_assert(sizeof(Grain) == 56);

// What can end a grain's current flight segment besides a pair collision.
enum Bound : std::uint8_t {
  kCrossXLo = 0, kCrossXHi, kCrossYLo, kCrossYHi,
  kWallLeft, kWallRight, kFloor, kCeiling,
  kNoBound,
  // A grain held outside the domain until its injection is retried (at
  // t_bound): it is in no cell (cell == kParked) and has no pair event.
  kInjectWait,
};

// Grain::cell of a grain waiting for injection.
inline constexpr std::uint32_t kParked = 0xffffffffu;

// a += x with the rounding error of every addition kept in c (Neumaier's
// variant of Kahan summation, in the branch-free TwoSum form): a + c is the
// sum with an error that does not grow with the number of terms.
inline void neumaier_add(double& a, double& c, double x) {
  const double t = a + x;
  const double z = t - a;
  c += (a - (t - z)) + (x - z);
  a = t;
}

// The one pending event of a grain: its earliest pair prediction and its
// earliest boundary event, kept separately so that a cell crossing only has to
// look at the newly adjacent cells.
struct Pending {
  double t_pair = kInf;
  double t_bound = kInf;
  std::uint32_t partner = 0;
  std::uint32_t partner_ncoll = 0;
  std::uint8_t bound = kNoBound;
};

// Indexed 4-ary min-heap of grains keyed by (time, id): a strict total order,
// so the pop sequence does not depend on the heap's internal layout (which is
// what makes a restored checkpoint continue bit-identically). Four children
// per node halve the depth of a binary heap and keep siblings in one cache line.
class EventHeap {
 public:
  struct Entry {
    double key;
    std::uint32_t id;
  };
  static constexpr std::uint32_t kArity = 4;

  void build(const std::vector<double>& keys) {
    const auto n = static_cast<std::uint32_t>(keys.size());
    heap_.resize(n);
    pos_.resize(n);
    for (std::uint32_t i = 0; i < n; ++i) heap_[i] = {keys[i], i};
    for (std::int64_t k = n > 1 ? (static_cast<std::int64_t>(n) - 2) / kArity : -1; k >= 0; --k) {
      sift_down(static_cast<std::uint32_t>(k));
    }
    for (std::uint32_t k = 0; k < n; ++k) pos_[heap_[k].id] = k;
  }
  const Entry& top() const { return heap_[0]; }
  bool empty() const { return heap_.empty(); }
  void update(std::uint32_t id, double key) {
    const std::uint32_t p = pos_[id];
    const double old = heap_[p].key;
    heap_[p].key = key;
    if (key < old) {
      sift_up(p);
    } else {
      sift_down(p);
    }
  }
  double key(std::uint32_t id) const { return heap_[pos_[id]].key; }

 private:
  static bool less(const Entry& a, const Entry& b) {
    return a.key < b.key || (a.key == b.key && a.id < b.id);
  }
  void sift_up(std::uint32_t p) {
    const Entry e = heap_[p];
    while (p > 0) {
      const std::uint32_t parent = (p - 1) / kArity;
      if (!less(e, heap_[parent])) break;
      heap_[p] = heap_[parent];
      pos_[heap_[p].id] = p;
      p = parent;
    }
    heap_[p] = e;
    pos_[e.id] = p;
  }
  void sift_down(std::uint32_t p) {
    const auto n = static_cast<std::uint32_t>(heap_.size());
    const Entry e = heap_[p];
    for (;;) {
      const std::uint32_t first = kArity * p + 1;
      if (first >= n) break;
      const std::uint32_t last = std::min(first + kArity, n);
      std::uint32_t c = first;
      for (std::uint32_t k = first + 1; k < last; ++k) {
        if (less(heap_[k], heap_[c])) c = k;
      }
      if (!less(heap_[c], e)) break;
      heap_[p] = heap_[c];
      pos_[heap_[p].id] = p;
      p = c;
    }
    heap_[p] = e;
    pos_[e.id] = p;
  }
  std::vector<Entry> heap_;
  std::vector<std::uint32_t> pos_;
};

}  // namespace detail

// Everything that defines the state of a run. Specialised subclasses
// (engine.cpp) implement the dynamics; checkpoint.cpp reads and writes this.
class EngineCore {
 public:
  virtual ~EngineCore() = default;
  virtual RunResult run(const RunLimits& limits) = 0;
  // Predicts every grain's pending events from scratch and rebuilds the heap.
  virtual void predict_all_grains() = 0;
  // Recomputes the heap from the pending events (after a restore).
  void rebuild_heap();

  Scene scene;
  // Grains are stored in spatial order (re-sorted by cell at every
  // re-synchronisation) so that neighbours are close in memory; ext maps a
  // storage slot to the grain's id (what observers and snapshots see).
  std::vector<detail::Grain> g;
  std::vector<detail::Pending> ev;
  std::vector<std::uint32_t> ext;
  // Collapse detection and the TC model, on the shifted clock (like every
  // time in the state, so their differences keep full resolution however
  // large the absolute time; sync() shifts them with the origin).
  std::vector<double> t_last;        // time of the grain's last collision (-inf: none)
  std::vector<double> streak_start;  // start of the current run of rapid collisions
  std::vector<std::uint32_t> streak; // length of that run

  // Cell grid: nx * ny cells of size cw * ch >= d_max; cell c holds
  // cell_n[c] grains listed in cell_m[c * cap ...].
  int nx = 1, ny = 1;
  double cw = 1, ch = 1;
  double x0 = 0;  // left edge (-width/2)
  std::uint32_t cap = 8;
  std::vector<std::uint32_t> cell_n, cell_m;

  detail::EventHeap heap;
  double t_now = 0;     // current time on the shifted clock
  double t_offset = 0;  // absolute time = t_offset + shifted time
  std::uint64_t next_sync = 0;  // event count at which the next re-synchronisation happens
  double sample_interval = 0;
  double next_sample = detail::kInf;  // shifted clock
  Counters counters;
  // Compensation terms of the Neumaier sums counters.energy_dissipated and
  // counters.energy_kept_by_model (the values reported are sum + compensation).
  double dissipated_comp = 0, kept_comp = 0;
  mutable Counters counters_view;  // what Engine::counters() returns
  detail::Rng rng;

  // The checks made every kCheckEvery events (RunLimits): the stall window
  // (start collision count and shifted time, the largest time per collision
  // of any earlier window, 0 before the first) and the no-collision guard.
  std::uint64_t next_check = 0;  // derived: the next multiple of kCheckEvery
  std::uint64_t stall_c0 = 0;
  double stall_t0 = 0;
  double stall_ref = 0;
  std::vector<std::uint32_t> stall_ncoll0;  // ncoll at the window's start (for the report; not saved)
  std::uint64_t quiet_collisions = 0, quiet_events = 0;  // (not saved)
  std::uint32_t waiting = 0;  // grains with cell == kParked

  std::vector<Observer*> observers;
  std::vector<Observer*> pair_obs, wall_obs, sieve_obs, inj_obs, sample_obs;

  // --- helpers used by every specialisation and by Engine's accessors ---
  double abs_time() const { return t_offset + t_now; }
  const Counters& counters_out() const;
  // Retry delay of a grain waiting for injection: d_max / v, v = max(|inject
  // velocity|, sqrt(|g| d_max)) (the time for a grain in the band to move
  // about one diameter).
  double inject_retry_delay() const;
  // Starts the stall window and the no-collision guard afresh at the current state.
  void reset_checks();
  // Position and velocity of grain i extrapolated to shifted time T (wrapped
  // into the box for periodic domains).
  void extrapolate(std::uint32_t i, double T, Vec2& r, Vec2& v) const;
  Snapshot snapshot_at(double T) const;
  void init_cells();
  std::uint32_t cell_of(double x, double y) const;
  void cell_insert(std::uint32_t i, std::uint32_t c);
  void cell_remove(std::uint32_t i, std::uint32_t c);
  // Renumbers the storage slots in cell order (grains, pending events,
  // partners, collapse records, cell lists); the heap must be rebuilt after.
  void reorder_spatially();
};

// Builds the specialisation of EngineCore that fits the scene.
std::unique_ptr<EngineCore> make_core(const Scene& scene);

}  // namespace granular
