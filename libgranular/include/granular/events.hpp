// granular — the typed event records the engine reports to observers.
//
// Every record is a plain struct whose fields have defaults and a comment with
// their units. Times are absolute simulated times. Grain ids are slot indices
// 0 .. N-1: when a grain escapes through the sieve its slot is reused by the
// injected grain (an Injection record marks the start of the new grain's life).
#pragma once

#include <cstdint>
#include <span>

#include "granular/vec.hpp"

namespace granular {

// A binary collision between grains i and j (paper Eq. 1).
//   q = (r2 - r1) / |r2 - r1|  (unit normal from grain i to grain j; in a
//   periodic domain r2 - r1 is the minimum image)
//   v1' = v1 + (1+mu)/2 ((v2 - v1).q) q,  v2' = v2 - (1+mu)/2 ((v2 - v1).q) q
// The momentum transferred from grain i to grain j is m (v2' - v2).
struct PairCollision {
  double time = 0.0;          // [time]
  std::uint32_t i = 0;        // first grain ("1" in the paper's formulas)
  std::uint32_t j = 0;        // second grain ("2")
  Vec2 r1, r2;                // [length] centres at contact (r2 as stored, wrapped)
  Vec2 v1_before, v2_before;  // [length/time]
  Vec2 v1_after, v2_after;    // [length/time]
  Vec2 q;                     // unit normal from i to j
  double distance = 0.0;      // [length] |r2 - r1| at contact (= sum of radii to rounding)
  double restitution = 1.0;   // mu actually used (the collapse models may set 1)
  double energy_lost = 0.0;   // [mass length^2/time^2] (1-mu^2)/4 m ((v1-v2).q)^2
};

enum class Wall : std::uint8_t { kLeft = 0, kRight = 1, kFloor = 2, kCeiling = 3 };

// A grain meeting a wall: v' = (-v_n, mu_wall v_t) (paper: side walls).
struct WallCollision {
  double time = 0.0;  // [time]
  std::uint32_t id = 0;
  Wall wall = Wall::kLeft;
  Vec2 r;                      // [length] centre at contact
  Vec2 v_before, v_after;      // [length/time]
  double restitution_t = 1.0;  // tangential factor used (mu_wall; 1 for the ceiling)
};

enum class SieveOutcome : std::uint8_t { kReflected = 0, kEscaped = 1 };

// A grain reaching the sieve floor y = radius: reflected (v_y -> -v_y) with
// probability p, otherwise removed (and replaced: see Injection).
struct SieveEvent {
  double time = 0.0;
  std::uint32_t id = 0;
  SieveOutcome outcome = SieveOutcome::kReflected;
  Vec2 r;                  // [length] centre at contact
  Vec2 v_before, v_after;  // v_after == v_before for an escape
};

// A new grain placed at the top after an escape; it reuses the escaped id.
struct Injection {
  double time = 0.0;
  std::uint32_t id = 0;
  Vec2 r;                      // [length]
  Vec2 v;                      // [length/time]
  double radius = 1.0;         // [length]
  double mass = 1.0;           // [mass]
  std::uint32_t attempts = 1;  // placements tried before one fitted
};

// A grain falling asleep or waking (Scene::rest; docs/physics.md "Grains at
// rest"). Asleep: its velocity is set from v_before to 0 and gravity stops
// acting on it (a fixed obstacle until woken; the kinetic energy
// m |v_before|^2 / 2 leaves the system there). Woken: gravity acts on it
// again and it starts from rest at r (v_before = 0). Emitted in event order
// with the other records: a sleep after the record of the event that made
// the grain calm, a wake (and the wakes it cascades to) before the pair
// record of the hit that woke it.
struct RestChange {
  double time = 0.0;  // [time]
  std::uint32_t id = 0;
  Vec2 r;              // [length] centre (where it rests)
  Vec2 v_before;       // [length/time] velocity just before (0 for a wake)
  bool asleep = true;  // true: fell asleep; false: woken
};

// A consistent view of every grain at one time (scheduled samples and the
// initial state). Spans are valid only during the callback.
struct Sample {
  double time = 0.0;
  std::uint64_t collisions = 0;    // pair collisions so far
  std::span<const Vec2> r;         // [length] indexed by id
  std::span<const Vec2> v;         // [length/time]
  std::span<const double> radius;  // [length]
  std::span<const double> mass;    // [mass]
  // 1 for a grain at rest (a fixed obstacle: v = 0, no gravity), 0 awake;
  // empty when the scene has no resting grains (rest.enabled = false).
  std::span<const std::uint8_t> asleep;
};

}  // namespace granular
