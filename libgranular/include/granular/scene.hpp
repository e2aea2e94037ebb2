// granular — the scene: a validated description of what a simulation contains.
//
// A Scene is plain data with in-class defaults (one comment per field with its
// units). It is normally read from a TOML file (docs/scenes.md lists every key)
// by load_scene(), which refuses every bad value with a message naming the
// file, the key, the value and the constraint:
//
//     scene.toml: domain.width = -3: must be > 0
//
// Units throughout: length in mean grain radii (mean diameter 2), mass in grain
// masses (all grains have mass 1 unless `grains.mass` says otherwise), time in
// the unit implied by the gravity magnitude given (sqrt(radius / |g|) when
// |g| = 1). Coordinates: x in [-width/2, +width/2], y in [0, height].
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include "granular/vec.hpp"

namespace granular {

// Thrown for every invalid scene; what() is the one-line message to print.
class SceneError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class DomainKind {
  kChute,     // side walls at x = ±width/2, sieve floor at y = 0, elastic ceiling at y = height
  kPeriodic,  // periodic in x and y: [-width/2, width/2) x [0, height)
  kBox,       // four walls; every wall uses the wall rule (normal reversed, tangential * mu_wall)
};

enum class InitKind {
  kLattice,   // triangular lattice filled row by row from the bottom
  kRandom,    // random sequential addition (no overlaps), up to packing ~0.5
  kFile,      // read from a text file: one grain per line "x y vx vy diameter"
  kCompress,  // Lubachevsky–Stillinger growth from a dilute start (granular/compress.hpp)
};

// init.kind = "compress": where the growth starts from.
enum class InitStart {
  kRandom,   // random sequential addition at packing fraction min(0.3, target / 2)
  kLattice,  // a triangular lattice over the region, grains as large as it allows
};

enum class CollapseModel {
  kNone,       // constant restitution mu always
  kTC,         // Luding & McNamara 1998: mu -> 1 if either grain collided less than tc ago
  kThreshold,  // mu -> 1 if the normal approach speed |(v1-v2).q| < v_threshold
};

// How a pair collision's impulse is evaluated (docs/physics.md, "Rounding in
// the collision rule"): the same rule in exact arithmetic, different rounding.
enum class ImpulseRule {
  kUnitNormal,  // along q = d / |d|: every elastic collision gains ~0.35 ulp of its normal energy
  kUnbiased,    // along d with (dv.d) / |d|^2: no square root, rounding without a sign
};

struct Scene {
  // --- provenance -----------------------------------------------------------
  std::string source = "<memory>";  // file name used in messages
  std::string text;                 // the TOML text the scene was parsed from
  std::string name;                 // [scene] name, free text

  // --- domain ---------------------------------------------------------------
  DomainKind domain = DomainKind::kChute;
  double width = 50.0;      // [length] chute width W (walls at ±W/2); box/periodic x extent
  double height = 300.0;    // [length] y extent (chute: ceiling height)
  Vec2 gravity{0.0, -1.0};  // [length/time^2] body force per unit mass

  // --- grains ---------------------------------------------------------------
  int grains = 3100;       // number of grains (constant: every escape is re-injected)
  double eps_d = 0.1;      // polydispersity: d_i = 2 + eps_d * delta_i, delta ~ N(0,1)
  double delta_cut = 3.0;  // delta is redrawn until |delta| <= delta_cut
  double mass = 1.0;       // [mass] every grain's mass (equal masses, paper Eq. 1)

  // --- collisions -----------------------------------------------------------
  double mu = 0.9;       // normal restitution between grains, 0 < mu <= 1
  double mu_wall = 0.9;  // wall rule v' = (-v_n, mu_wall * v_t); paper: mu_wall = mu
  CollapseModel collapse_model = CollapseModel::kNone;
  double tc = 1e-4;           // [time] TC model duration
  double v_threshold = 1e-6;  // [length/time] restitution threshold speed
  // The arithmetic of the impulse; an engine's state carries it from then on
  // (EngineState::impulse_rule), so a restored run keeps the rule it had.
  ImpulseRule impulse_rule = ImpulseRule::kUnitNormal;

  // Collapse detection (always on): a grain that suffers `collapse_count`
  // consecutive collisions each less than `collapse_dt` after the previous one
  // stops the run with a report (grains, time, rate).
  int collapse_count = 10000;
  double collapse_dt = 1e-9;  // [time]

  // --- resting grains ([rest], docs/physics.md "Grains at rest") ---------------
  // Off by default (every scene then runs bit for bit as without it). When
  // on, a grain slower than rest_v_sleep (at each of its events for
  // rest_t_sleep) and held in frictionless equilibrium by static supports
  // (the floor, walls, resting grains, each within rest_gap) falls asleep:
  // velocity 0, out of the event queue, a fixed obstacle for the others. An
  // impact on it slower than rest_v_wake (normal speed) bounces off it, and
  // wakes it (and what it supports) otherwise. Impacts on obstacles slower
  // than rest_v_elastic are elastic, and every obstacle rebound leaves with a
  // normal speed of at least rest_v_min (so a grain at rest against a
  // support it is not stable on slides off it in small hops).
  bool rest = false;
  double rest_v_sleep = 0.1;     // [length/time]
  double rest_t_sleep = 0.0;     // [time] 0: at the first slow, supported event
  double rest_v_wake = 0.5;      // [length/time]
  double rest_gap = 1e-4;        // [length] largest gap to a support that counts as contact
  double rest_v_elastic = 0.01;  // [length/time] obstacle impacts slower than this are elastic
  double rest_v_min = 1e-3;      // [length/time] smallest normal speed of an obstacle rebound

  // --- sieve and injection (chute only) --------------------------------------
  bool sieve = true;  // false: the floor is a plain wall (wall rule); must be false unless chute
  double p = 0.5;     // probability that a grain hitting the floor is reflected
  // A grain that escapes is replaced by a new grain (new diameter drawn) with
  // x uniform in [-W/2 + r, W/2 - r] and y uniform in the injection band
  // [inject_height, height - r], velocity inject_velocity; the position is
  // redrawn while it overlaps any grain, up to inject_tries draws (then the
  // run stops with an error naming the time).
  double inject_height = 250.0;     // [length] bottom of the injection band
  Vec2 inject_velocity{0.0, -5.0};  // [length/time] (about the column's flow speed)
  int inject_tries = 1000;

  // --- initial state -----------------------------------------------------------
  InitKind init = InitKind::kLattice;
  std::string init_file;          // for InitKind::kFile (relative to the scene file)
  double init_temperature = 1.0;  // [length^2/time^2] Gaussian velocities, zero mean
  double init_spacing = 1.0;      // lattice spacing in units of the largest diameter
  double init_fill_height = 0.0;  // [length] random init: region height (0 = auto)
  // init.kind = "compress" (docs/scenes.md, docs/physics.md):
  double init_packing_fraction = 0.0;  // target area fraction; 0 = the domain's own (periodic, box); chute: required
  InitStart init_start = InitStart::kLattice;
  double init_growth_rate = 0.01;  // dD/dt of a mean grain, in units of the rms speed held at 1 during growth
  std::uint64_t init_max_events = 200000000;  // growth stops with an error after this many events

  // --- engine ------------------------------------------------------------------
  std::uint64_t seed = 1;
  // Every `sync_every` events all grains are brought to the current time and
  // the time origin is shifted (keeps the arithmetic near t = 0).
  std::uint64_t sync_every = 1000000;

  // Derived, valid after validate():
  double d_max() const { return 2.0 + eps_d * delta_cut; }
  double d_min() const { return 2.0 - eps_d * delta_cut; }
  bool has_gravity() const { return gravity.x != 0.0 || gravity.y != 0.0; }
  bool has_injection() const { return domain == DomainKind::kChute && sieve && p < 1.0; }
};

// Reads and validates a scene file. Throws SceneError naming the file and key.
Scene load_scene(const std::string& path);

// Parses TOML text (source names it in messages). Throws SceneError.
Scene parse_scene(const std::string& text, const std::string& source);

// The scene with keys changed, each assignment "TABLE.KEY=VALUE" (VALUE in
// TOML syntax; a bare word is a string: collisions.collapse_model=tc). The
// result is parsed and validated exactly like a file (its text is the edited
// TOML); an unknown key or a bad value throws SceneError naming the source,
// the key and the assignment.
Scene set_scene_keys(const Scene& scene, const std::vector<std::string>& assignments);

// Checks every constraint; throws SceneError on the first violation.
void validate(const Scene& scene);

// Optional initial state for InitKind::kFile (diameters included).
struct GrainState {
  Vec2 r;
  Vec2 v;
  double diameter = 2.0;
};
std::vector<GrainState> load_initial_state(const Scene& scene);

}  // namespace granular
