// granular estimators — what the kinematics layer hands to estimators.
//
// Estimators do not see raw engine events. A kinematics layer (one per grid
// and window set, shared by every estimator in an EstimatorSet that uses the
// same grid) keeps each grain's state between events (time, position,
// velocity, cell) — the observer sees every velocity change: pair
// collisions, walls, sieve, injections — and turns the events into:
//
//   Flight      a grain's free flight, split exactly at cell faces (the
//               trajectory r(t) = r0 + v0 t + g t^2/2 is solved for each face
//               it meets) and at window boundaries: pieces (a cell, a duration
//               and the exact time integrals of the motion over it) and face
//               crossings (face, direction, velocity at the crossing). The
//               consecutive segments a grain spends in one cell and window,
//               between however many of its events, are summed into one piece
//               and delivered when it leaves the cell or the window (or when the
//               state is read): the integrals are additive, and the cell's sums
//               are then touched once per stay instead of once per collision.
//   Branch      a pair collision with its branch vector r12 = r2 - r1 split over
//               the cells it crosses (fraction w of its length in each cell,
//               summing to 1) and the faces it crosses (direction from grain 1
//               to grain 2), as in the Irving-Kirkwood line split (MercuryCG).
//   PointEvent  a wall hit, sieve reflection, escape or injection at the
//               grain's cell: the momentum m (v_after - v_before) given to the
//               cell (escape: v_after = 0; injection: v_before = 0).
//
// Cell membership is tracked, not recomputed: a grain's cell changes only at
// the face crossings reported, so that counts, fluxes and contents agree
// exactly (to rounding) and momentum balance holds per cell as an identity.
// Pieces outside the grid are not reported; faces outside the grid neither.
#pragma once

#include <cstdint>
#include <span>

#include "granular/events.hpp"
#include "granular/vec.hpp"

namespace granular::estimators {

// What an estimator needs from the kinematics (a bitwise OR).
enum Need : std::uint32_t {
  kNeedFlights = 1u << 0,     // Flight pieces and face crossings (implies grain tracking)
  kNeedBranches = 1u << 1,    // Branch for every pair collision
  kNeedPoints = 1u << 2,      // PointEvent for walls, sieve, escapes, injections, sleeps, wakes
  kNeedEnergyFlux = 1u << 3,  // FlightPiece::ikev (int (|v|^2/2) v ds) filled in
  kNeedSamples = 1u << 4,     // the engine's scheduled samples (Estimator::on_state_sample)
  // A Branch for every pair collision without the split: event, window, r12
  // and masses only (cell1 = cell2 = -1, no pieces, no crossings), for an
  // estimator that needs the collision but not where its branch lies. When
  // another estimator on the same layer needs kNeedBranches, the full Branch
  // is passed (the extra fields are then simply unused).
  kNeedPairs = 1u << 5,
};

// Time spent in one cell, with the exact integrals of the motion over it.
// A piece may sum several consecutive segments of one grain's flight in the
// same cell and window: then t, r and v describe the start of the first
// segment only, and dt and the integrals the whole.
struct FlightPiece {
  double t = 0.0;   // [time] absolute start of the (first) segment
  double dt = 0.0;  // [time] total duration (> 0)
  Vec2 r;           // [length] position at t (in a periodic grid: the image inside the box)
  Vec2 v;           // [length/time] velocity at t
  std::int32_t cell = 0;
  // Exact time integrals over the piece, computed once for every estimator:
  Vec2 iv;                                 // [length] int v ds
  double ixx = 0.0, ixy = 0.0, iyy = 0.0;  // [length^2/time] int v_a v_b ds
  Vec2 ir;                                 // [length time] int r ds
  Vec2 ikev;                               // [length^3/time^2] int (|v|^2/2) v ds (only with kNeedEnergyFlux)
};

enum class Axis : std::int8_t { kX = 0, kY = 1 };

struct FaceCrossing {
  double t = 0.0;         // [time]
  Vec2 v;                 // [length/time] velocity at the crossing (flights only)
  std::int32_t face = 0;  // flat x-face or y-face index (grid.hpp)
  Axis axis = Axis::kX;   // kX: an x-face (vertical line), kY: a y-face
  std::int8_t dir = 1;    // +1: crossing towards +x (+y); -1 towards -x (-y)
};

struct Flight {
  std::uint32_t id = 0;
  double mass = 1.0;        // [mass]
  double radius = 1.0;      // [length]
  Vec2 g;                   // [length/time^2] gravity
  std::int64_t window = 0;  // every piece and crossing lies in this window
  std::span<const FlightPiece> pieces;
  std::span<const FaceCrossing> crossings;
};

struct BranchPiece {
  std::int32_t cell = 0;
  double w = 0.0;  // fraction of |r12| inside the cell
};

struct Branch {
  const PairCollision* event = nullptr;  // the engine's record (velocities, q, restitution)
  std::int64_t window = 0;
  std::int32_t cell1 = -1, cell2 = -1;  // cells of grain 1 and grain 2 (-1: outside the grid)
  Vec2 r12;                             // [length] branch vector r2 - r1 (minimum image), = distance * q
  double mass1 = 1.0, mass2 = 1.0;      // [mass]
  std::span<const BranchPiece> pieces;
  std::span<const FaceCrossing> crossings;  // t = collision time, v unused
};

// kSleep: a grain falls asleep (v_before its velocity, v_after 0; from then on
// it rests at r without gravity); kWake: it wakes (both velocities 0).
enum class PointKind : std::uint8_t {
  kWall = 0,
  kSieveReflection = 1,
  kEscape = 2,
  kInjection = 3,
  kSleep = 4,
  kWake = 5
};

struct PointEvent {
  PointKind kind = PointKind::kWall;
  double time = 0.0;
  std::int64_t window = 0;
  std::int32_t cell = -1;  // -1: outside the grid
  std::uint32_t id = 0;
  double mass = 1.0;
  Vec2 r;                  // [length] the grain's centre
  Vec2 v_before, v_after;  // [length/time]
};

}  // namespace granular::estimators
