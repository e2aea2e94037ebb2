// granular — the engine's private state, shared by the scene-specialised
// implementations (engine.cpp) and the state seam (engine_state.cpp).
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <vector>

#include "granular/dispatch.hpp"
#include "granular/engine.hpp"
#include "event_queue.hpp"
#include "granular/large_pages.hpp"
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
  kCrossXLo = 0,
  kCrossXHi,
  kCrossYLo,
  kCrossYHi,
  kWallLeft,
  kWallRight,
  kFloor,
  kCeiling,
  kNoBound,
  // A grain held outside the domain until its injection is retried (at
  // t_bound): it is in no cell (cell == kParked) and has no pair event.
  kInjectWait,
  // A resting grain (Scene::rest): velocity 0, no gravity, no pending event
  // (t_pair = t_bound = inf); it moves again only when woken.
  kAsleep,
};

// Grain::cell of a grain waiting for injection.
inline constexpr std::uint32_t kParked = 0xffffffffu;

// The Z-order cell index (EngineCore::zorder): tiles of kZTile x kZTile cells
// in row-major order (tiles_x per row), each tile in Morton order.
// z_spread moves bits 0..3 of v to the even bits 0..6; z_compact the even
// bits back to bits 0..3.
inline constexpr int kZTileBits = 4;
inline constexpr int kZTile = 1 << kZTileBits;
inline std::uint32_t z_spread(std::uint32_t v) {
  v = (v | (v << 2)) & 0x33u;
  return (v | (v << 1)) & 0x55u;
}
inline std::uint32_t z_compact(std::uint32_t v) {
  v &= 0x55u;
  v = (v | (v >> 1)) & 0x33u;
  return (v | (v >> 2)) & 0x0fu;
}
inline std::uint32_t z_cell(std::uint32_t cx, std::uint32_t cy, std::uint32_t tiles_x) {
  const std::uint32_t tile = (cy >> kZTileBits) * tiles_x + (cx >> kZTileBits);
  return (tile << (2 * kZTileBits)) | z_spread(cx & (kZTile - 1)) | (z_spread(cy & (kZTile - 1)) << 1);
}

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

// The cell lists: the grains of cell c (c = cy * nx + cx, a 32-bit index) in
// insertion order, with removal moving the last member into the freed slot, so
// the order depends only on the sequence of inserts and removes. Two storages
// behind one interface, chosen by init() from the grid size and the grain
// count; both give the same members in the same order, so the choice changes
// memory and speed, never a trajectory:
// - dense (the grid has at most kDenseCellsPerGrain cells per grain, or few
//   cells): block b = c; count n_[c] and members m_[c * cap ...]. One load
//   per cell; memory 4 (cap + 1) bytes per cell.
// - sparse: an open-addressing hash (linear probing, load <= 1/2, deletion by
//   backward shift) from occupied cells to blocks drawn from a pool of one
//   block per grain (a cell in the table holds at least one grain). Memory
//   4 (cap + 1) + 16 bytes per grain, whatever the domain's area: a tall
//   chute with few grains fits in a few kB.
class CellLists {
 public:
  static constexpr std::uint32_t kNone = 0xffffffffu;
  static constexpr std::size_t kDenseCellsPerGrain = 4;
  static constexpr std::size_t kDenseCellsAlways = std::size_t{1} << 16;

  // Whether a grid of `cells` cells for `grains` grains is stored densely.
  static bool dense_for(std::size_t cells, std::size_t grains) {
    return cells <= kDenseCellsAlways || cells <= kDenseCellsPerGrain * grains;
  }
  // Bytes the storage of init(cells, grains, cap) takes.
  static std::size_t bytes_for(std::size_t cells, std::size_t grains, std::uint32_t cap) {
    if (dense_for(cells, grains)) return (cells + 1) * (std::size_t{cap} + 1) * 4;
    return (std::max<std::size_t>(grains, 1) + 1) * (std::size_t{cap} + 1) * 4 + table_size(grains) * 8;
  }

  void init(std::size_t cells, std::size_t grains, std::uint32_t cap) {
    cap_ = cap;
    cells_ = cells;
    sparse_ = !dense_for(cells, grains);
    const std::size_t blocks = sparse_ ? std::max<std::size_t>(grains, 1) : cells;
    // One more block, always empty: what find() gives for an empty cell of
    // the sparse storage, so that a lookup needs no test of its result.
    empty_ = static_cast<std::uint32_t>(blocks);
    n_.assign(blocks + 1, 0);
    m_.assign((blocks + 1) * cap + kGatherCopy, 0);  // gather() reads kGatherCopy past a block's count
    if (sparse_) {
      table_.assign(table_size(grains), Slot{kNone, kNone});
      mask_ = table_.size() - 1;
      free_.resize(blocks);
      // Blocks are handed out lowest first (the stack's top is block 0).
      for (std::size_t b = 0; b < blocks; ++b) free_[b] = static_cast<std::uint32_t>(blocks - 1 - b);
    } else {
      table_.clear();
      free_.clear();
      mask_ = 0;
    }
  }
  bool sparse() const { return sparse_; }
  std::uint32_t cap() const { return cap_; }
  std::size_t cells() const { return cells_; }

  // The block holding cell c's members (an empty block when the sparse
  // storage has no entry for c).
  std::uint32_t find(std::uint32_t c) const {
    if (!sparse_) return c;
    for (std::size_t h = hash(c);; h = (h + 1) & mask_) {
      const Slot& s = table_[h];
      if (s.key == c) return s.block;
      if (s.key == kNone) return empty_;
    }
  }
  std::uint32_t block_count(std::uint32_t b) const { return n_[b]; }
  const std::uint32_t* block_members(std::uint32_t b) const { return &m_[static_cast<std::size_t>(b) * cap_]; }
  // Appends cell c's members to out and returns their number. The first
  // kGatherCopy slots are copied whatever the count (one fixed-size move, no
  // branch on the count for the common few members); out must have room for
  // cap() + kGatherCopy entries beyond what is filled.
  static constexpr std::uint32_t kGatherCopy = 4;
  std::uint32_t gather(std::uint32_t c, std::uint32_t* out) const {
    const std::uint32_t b = find(c);
    const std::uint32_t n = n_[b];
    const std::uint32_t* m = block_members(b);
    std::memcpy(out, m, kGatherCopy * sizeof(std::uint32_t));
    for (std::uint32_t k = kGatherCopy; k < n; ++k) out[k] = m[k];
    return n;
  }
  // Number of grains in cell c and a pointer to them (valid until the next change).
  std::uint32_t count(std::uint32_t c) const { return block_count(find(c)); }
  const std::uint32_t* members(std::uint32_t c) const {
    const std::uint32_t b = find(c);
    return n_[b] == 0 ? nullptr : block_members(b);
  }

  // Appends grain i to cell c; false when the cell is full (overlapping grains).
  bool insert(std::uint32_t c, std::uint32_t i) {
    std::uint32_t b = c;
    if (sparse_) {
      std::size_t h = hash(c);
      for (; table_[h].key != kNone && table_[h].key != c; h = (h + 1) & mask_) {
      }
      if (table_[h].key == kNone) {
        if (free_.empty()) return false;  // more occupied cells than grains: cannot happen
        table_[h] = {c, free_.back()};
        free_.pop_back();
      }
      b = table_[h].block;
    }
    std::uint32_t& n = n_[b];
    if (n >= cap_) return false;
    m_[static_cast<std::size_t>(b) * cap_ + n++] = i;
    return true;
  }
  // Removes grain i from cell c (the last member takes its slot); false when
  // i is not there.
  bool remove(std::uint32_t c, std::uint32_t i) {
    const std::uint32_t b = find(c);
    if (b == empty_) return false;
    std::uint32_t* m = &m_[static_cast<std::size_t>(b) * cap_];
    std::uint32_t& n = n_[b];
    for (std::uint32_t k = 0; k < n; ++k) {
      if (m[k] == i) {
        m[k] = m[--n];
        if (n == 0 && sparse_) erase(c);
        return true;
      }
    }
    return false;
  }
  // Empties every cell (keeps the storage).
  void clear() {
    if (!sparse_) {
      std::fill(n_.begin(), n_.end(), 0u);
      return;
    }
    for (Slot& s : table_) {
      if (s.key != kNone) {
        n_[s.block] = 0;
        free_.push_back(s.block);
        s = {kNone, kNone};
      }
    }
    std::sort(free_.begin(), free_.end(), std::greater<>());  // lowest first again
  }
  std::size_t bytes() const { return (n_.size() + m_.size()) * 4 + table_.size() * 8 + free_.capacity() * 4; }
  // Renumbers every member i as slot[i], keeping each list's order.
  void remap(const std::vector<std::uint32_t>& slot) {
    for (std::size_t b = 0; b < n_.size(); ++b) {
      std::uint32_t* m = &m_[b * cap_];
      for (std::uint32_t k = 0; k < n_[b]; ++k) m[k] = slot[m[k]];
    }
  }

 private:
  struct Slot {
    std::uint32_t key, block;
  };
  static std::size_t table_size(std::size_t grains) {
    std::size_t t = 16;
    while (t < 2 * grains) t *= 2;
    return t;
  }
  std::size_t hash(std::uint32_t c) const {
    return static_cast<std::size_t>((static_cast<std::uint64_t>(c) * 0x9E3779B97F4A7C15ull) >> 32) & mask_;
  }
  void erase(std::uint32_t c) {
    std::size_t h = hash(c);
    while (table_[h].key != c) h = (h + 1) & mask_;
    free_.push_back(table_[h].block);
    // Backward-shift deletion: pull later members of the probe run into the hole.
    std::size_t hole = h;
    for (std::size_t k = (h + 1) & mask_; table_[k].key != kNone; k = (k + 1) & mask_) {
      const std::size_t home = hash(table_[k].key);
      // k's entry may move to the hole when its home is not in (hole, k].
      if (((k - home) & mask_) >= ((k - hole) & mask_)) {
        table_[hole] = table_[k];
        hole = k;
      }
    }
    table_[hole] = {kNone, kNone};
  }

  bool sparse_ = false;
  std::uint32_t empty_ = 0;  // the always-empty block
  std::uint32_t cap_ = 8;
  std::size_t cells_ = 0;
  large_vector<std::uint32_t> n_, m_;
  std::vector<Slot> table_;
  std::size_t mask_ = 0;
  std::vector<std::uint32_t> free_;
};

}  // namespace detail

// The cell grid a scene implies: nx * ny cells of cell_w * cell_h (each side >= d_max),
// at most cell_cap grains per cell (an area bound).
struct GridShape {
  int nx = 1, ny = 1;
  double cell_w = 1, cell_h = 1;
  std::uint32_t cell_cap = 8;
  std::size_t cells() const { return static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny); }
};
GridShape grid_shape(const Scene& scene);

// Everything that defines the state of a run. Specialised subclasses
// (engine.cpp) implement the dynamics; engine_state.cpp copies it to and from an EngineState.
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
  // re-synchronisation) so that neighbours are close in memory; grain_id maps a
  // storage slot to the grain's id (what observers and snapshots see).
  detail::large_vector<detail::Grain> grains;
  detail::large_vector<detail::Pending> pending;
  detail::large_vector<std::uint32_t> grain_id;
  // Tie rank of the grain in each slot: the slot the row-major order would
  // give it (grains sorted stably by row-major cell at every
  // re-synchronisation, as the engine stored them before the Z order), a
  // permutation of 0 .. N-1 that does not depend on the storage order. Exact
  // ties of the heap (EventHeap) and of the pair scan (PairScan::rank) go to
  // the smaller rank, and checkpoints are written in rank order, so
  // trajectories and files are those of the row-major engine whatever the
  // storage order. Equal to the slot while the cells are in row-major order.
  detail::large_vector<std::uint32_t> rank;
  // The slots in rank order (the inverse of rank).
  std::vector<std::uint32_t> by_rank() const {
    std::vector<std::uint32_t> inv(rank.size());
    for (std::uint32_t i = 0; i < rank.size(); ++i) inv[rank[i]] = i;
    return inv;
  }
  // Collapse detection and the TC model, on the shifted clock (like every
  // time in the state, so their differences keep full resolution however
  // large the absolute time; sync() shifts them with the origin).
  detail::large_vector<double> t_last;         // time of the grain's last collision (-inf: none)
  detail::large_vector<double> streak_start;   // start of the current run of rapid collisions
  detail::large_vector<std::uint32_t> streak;  // length of that run

  // Cell grid: nx * ny cells of size cell_w * cell_h >= d_max (at most 2^32 - 1
  // cells: a 32-bit index); cells holds each cell's grains (at most cell_cap).
  int nx = 1, ny = 1;
  double cell_w = 1, cell_h = 1;
  double x0 = 0;  // left edge (-width/2)
  std::uint32_t cell_cap = 8;
  detail::CellLists cells;
  // The order of the cells' index (and with it of the cell lists' blocks and,
  // after each re-synchronisation, of the grains' storage): row-major
  // (c = cy nx + cx) or, on large grids (zorder), detail::z_cell: tiles of
  // 16 x 16 cells in row-major order, each tile in Z (Morton) order, so that
  // the 3 x 3 neighbourhood of a cell lies in a few short runs of memory
  // instead of three rows N^1/2 cells apart (docs/performance.md, "The
  // engine at large N"). Files always store row-major cells
  // (cell_to_rowmajor / cell_from_rowmajor).
  static constexpr int kTile = detail::kZTile;
  bool zorder = false;
  std::uint32_t tiles_x = 1;  // tiles per row (zorder)
  // z_cell(cx, cy) = z_col[cx] + z_row[cy] (the tile's column and the
  // x bits; the tile's row and the y bits: disjoint bits, so the sum is the
  // index): two loads from small tables instead of the bit interleaving in
  // the neighbour walk (13% more instructions per collision measured with it).
  std::vector<std::uint32_t> z_col, z_row;

  detail::EventHeap heap;
  double t_now = 0;             // current time on the shifted clock
  double t_offset = 0;          // absolute time = t_offset + shifted time
  std::uint64_t next_sync = 0;  // event count at which the next re-synchronisation happens
  double sample_interval = 0;
  double next_sample = detail::kInf;  // shifted clock
  Counters counters;
  // Compensation terms of the Neumaier sums counters.energy_dissipated and
  // counters.energy_kept_by_model (the values reported are sum + compensation).
  double dissipated_comp = 0, kept_comp = 0;
  // The arithmetic of a pair collision's impulse (docs/physics.md, "Rounding
  // in the collision rule"): kImpulseUnitNormal, along the normal
  // q = d / |d| (every engine built from a scene, and every state written
  // before the choice existed), or kImpulseUnbiased, along d itself with
  // (Δv·d) / |d|²: no square root, and no systematic energy gain per
  // collision (chosen through EngineState::impulse_rule).
  static constexpr std::uint64_t kImpulseUnitNormal = 0, kImpulseUnbiased = 1;
  std::uint64_t impulse_rule = kImpulseUnitNormal;
  mutable Counters counters_view;  // what Engine::counters() returns
  detail::Rng rng;

  // The checks made every kCheckEvery events (RunLimits): the stall window
  // (its start in pair collisions and in velocity changes, its start on the
  // shifted clock, the largest time per velocity change of any earlier
  // window, 0 before the first) and the no-collision guard.
  std::uint64_t next_check = 0;  // derived: the next multiple of kCheckEvery
  std::uint64_t stall_c0 = 0;
  std::uint64_t stall_v0 = 0;
  double stall_t0 = 0;
  double stall_ref = 0;
  std::vector<std::uint32_t> stall_ncoll0;               // ncoll at the window's start (for the report; not saved)
  std::uint64_t quiet_collisions = 0, quiet_events = 0;  // (not saved)
  std::uint32_t waiting = 0;                             // grains with cell == kParked

  // Resting grains (Scene::rest; rest_impl.hpp). Both vectors are empty when
  // the scene has no resting grains. gravity_factor[i]: grain i's gravity factor, 1 in
  // flight, 0 at rest (a fixed obstacle: velocity 0, pending.bound == kAsleep),
  // what PairScan::gm reads. rest_since[i]: for a resting grain the time it
  // fell asleep; for an awake one the start of its current run of calm
  // events (+inf: none); on the shifted clock.
  detail::large_vector<double> gravity_factor;
  detail::large_vector<double> rest_since;
  std::uint32_t sleeping = 0;  // grains at rest
  bool is_asleep(std::uint32_t i) const { return !gravity_factor.empty() && gravity_factor[i] == 0.0; }
  // Sizes gravity_factor and rest_since for the scene (every grain awake).
  void init_rest() {
    const bool on = scene.rest;
    gravity_factor.assign(on ? grains.size() : 0, 1.0);
    rest_since.assign(on ? grains.size() : 0, kInfRest);
    sleeping = 0;
  }
  static constexpr double kInfRest = std::numeric_limits<double>::infinity();

  Dispatch observers;  // the attached observers, one list per event kind

  // --- helpers used by every specialisation and by Engine's accessors ---
  double abs_time() const { return t_offset + t_now; }
  const Counters& counters_out() const;
  // Retry delay of a grain waiting for injection: d_max / v, v = max(|inject
  // velocity|, sqrt(|g| d_max)) (the time for a grain in the band to move
  // about one diameter).
  double inject_retry_delay() const;
  // Starts the stall window and the no-collision guard afresh at the current state.
  void reset_checks();
  // Every velocity change so far: pair collisions (bounces off resting grains
  // included), wall and ceiling hits, floor (sieve) reflections. What the
  // stall window counts: a grain bouncing on a face at ever shorter intervals
  // stalls the clock without any pair collision.
  std::uint64_t velocity_changes() const {
    return counters.collisions + counters.wall_collisions + counters.sieve_reflections;
  }
  // Position and velocity of grain i extrapolated to shifted time T (wrapped
  // into the box for periodic domains).
  void extrapolate(std::uint32_t i, double T, Vec2& r, Vec2& v) const;
  Snapshot snapshot_at(double T) const;
  // Sizes the grid for the scene and `grains` grains (all cells empty);
  // throws SceneError naming the memory it would need when that cannot be had.
  void init_cells(std::size_t n_grains);
  void init_cells() { init_cells(grains.size()); }
  std::uint32_t cell_of(double x, double y) const;
  std::uint32_t cell_at(int cx, int cy) const {
    const auto x = static_cast<std::uint32_t>(cx), y = static_cast<std::uint32_t>(cy);
    if (zorder) return z_col[x] + z_row[y];  // = detail::z_cell(x, y, tiles_x): its bits split by coordinate
    return y * static_cast<std::uint32_t>(nx) + x;
  }
  int cell_x(std::uint32_t c) const {
    if (zorder) return static_cast<int>((c >> (2 * detail::kZTileBits)) % tiles_x * kTile + detail::z_compact(c));
    return static_cast<int>(c % static_cast<std::uint32_t>(nx));
  }
  int cell_y(std::uint32_t c) const {
    if (zorder) return static_cast<int>((c >> (2 * detail::kZTileBits)) / tiles_x * kTile + detail::z_compact(c >> 1));
    return static_cast<int>(c / static_cast<std::uint32_t>(nx));
  }
  // The row-major index of cell c and back (files store row-major cells).
  std::uint32_t cell_to_rowmajor(std::uint32_t c) const {
    if (!zorder || c == detail::kParked) return c;
    return static_cast<std::uint32_t>(cell_y(c)) * static_cast<std::uint32_t>(nx) +
           static_cast<std::uint32_t>(cell_x(c));
  }
  std::uint32_t cell_from_rowmajor(std::uint32_t r) const {
    if (!zorder || r == detail::kParked) return r;
    const auto w = static_cast<std::uint32_t>(nx);
    return cell_at(static_cast<int>(r % w), static_cast<int>(r / w));
  }
  // Grids with at least this many cells (and dense cell lists, and no
  // resting grains) take the Z order; GRANULAR_CELL_ORDER=row or =z in the
  // environment forces one order (a measurement switch: the order changes
  // no trajectory).
  static constexpr std::size_t kZOrderMinCells = std::size_t{1} << 18;
  void cell_insert(std::uint32_t i, std::uint32_t c);
  void cell_remove(std::uint32_t i, std::uint32_t c);
  // Renumbers the storage slots in cell order (grains, pending events,
  // partners, collapse records, cell lists) and gives every grain its new tie
  // rank (its slot in the row-major order); the heap must be rebuilt after.
  void reorder_spatially();
  // Moves the grains into the cells' order keeping their ranks and every
  // cell list's member order (after a start or a restore, whose slots are in
  // rank order); nothing to do in row-major order. The heap must be rebuilt
  // after.
  void apply_layout();
  // Moves slot order[k] to slot k in every per-grain array (ranks included)
  // and renumbers the partners; the cell lists' members are renumbered in
  // place when remap_cells (else the caller rebuilds them).
  void permute_slots(const std::vector<std::uint32_t>& order, bool remap_cells);
  // Identity ranks (slots in rank order).
  void init_rank() {
    rank.resize(grains.size());
    for (std::uint32_t i = 0; i < rank.size(); ++i) rank[i] = i;
  }
};

// Builds the specialisation of EngineCore that fits the scene.
std::unique_ptr<EngineCore> make_core(const Scene& scene);

}  // namespace granular
