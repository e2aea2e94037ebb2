// granular — the event-driven engine.
//
// Exact event-driven dynamics of inelastic hard disks (Denniston & Li 1999):
// free flight under uniform gravity between instantaneous binary collisions,
// wall collisions and sieve events. One pending event per grain (Smallenburg
// 2022): each grain keeps its earliest predicted pair event and its earliest
// boundary event (cell crossing, wall, floor); an indexed heap orders grains by
// the earlier of the two. Stale pair events are detected by collision counters
// and re-predicted when they surface. Grains are advanced lazily (each keeps
// its own local time) and re-synchronised every Scene::sync_every events.
//
// The engine is specialised at construction for the scene's features (gravity
// or straight flights; walls or periodic images; sieve/injection or not), so a
// feature the scene does not use costs nothing per event. Observers are
// notified from one place; a record nobody wants is never built.
//
//   granular::Engine engine(granular::load_scene("data/scenes/chute-w50-mu0.9-p0.5.toml"));
//   engine.attach(&my_observer);
//   auto result = engine.run({.collisions = 1'000'000});
#pragma once

#include <cstdint>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "granular/engine_state.hpp"
#include "granular/events.hpp"
#include "granular/observer.hpp"
#include "granular/scene.hpp"

namespace granular {

// What a run() call should do before returning. Limits are counted from the
// start of the call; the first one reached stops it. 0 / infinity = no limit.
//
// Besides the limits, run() watches for runs that cannot get anywhere; every
// such check is made at fixed event counts (multiples of kCheckEvery, counted
// since the engine was created), never per event, so it costs nothing on the
// hot path and a restored checkpoint checks at the same events (docs/physics.md):
// - stall: the simulated time per pair collision, measured over windows of
//   max(1e5, 100 N) collisions, falls below stall_ratio times the largest value
//   of any earlier window (StopReason::kStalled);
// - no collisions: with a collision limit set, max_events_without_collision
//   events pass without a single pair collision (StopReason::kNoCollisions);
//   with fewer than two grains the run stops at once (both only while
//   max_events_without_collision > 0).
struct RunLimits {
  std::uint64_t collisions = 0;                               // pair collisions to perform
  std::uint64_t events = 0;                                   // events of any kind to process
  double duration = std::numeric_limits<double>::infinity();  // [time]
  // [s] CPU time of this process spent in this call (checked every
  // kCheckEvery events, so the call may overrun by that many events).
  double cpu_seconds = std::numeric_limits<double>::infinity();
  double stall_ratio = 1e-4;                                 // 0: no stall detection
  std::uint64_t max_events_without_collision = 100'000'000;  // 0: no guard; used only with `collisions`
  // Scene::rest: stop with StopReason::kAtRest as soon as every grain rests.
  // (Without it a run whose grains all rest also stops so, unless a duration
  // is set: the clock then moves to the duration, the state unchanged.)
  bool until_rest = false;
};

// Events between two checks of the limits that are not counted per event
// (CPU time, stall, no collisions).
inline constexpr std::uint64_t kCheckEvery = 65536;

enum class StopReason {
  kCollisions,    // the collision limit was reached
  kEvents,        // the event limit was reached
  kTime,          // the duration was reached (the state is exactly at that time)
  kCollapse,      // inelastic collapse detected (see RunResult::message)
  kCpuTime,       // RunLimits::cpu_seconds was used up
  kStalled,       // the time per collision fell by RunLimits::stall_ratio (see RunResult::message)
  kNoCollisions,  // a collision limit that cannot be reached: < 2 grains, or no pair collision for a long time
  kAtRest,        // Scene::rest: every grain rests (nothing can happen any more)
};

// "collisions", "events", "time", "collapse", "cpu_time", "stalled", "no_collisions", "at_rest".
const char* stop_reason_name(StopReason reason);

struct RunResult {
  StopReason reason = StopReason::kCollisions;
  std::uint64_t collisions = 0;  // pair collisions performed in this call
  std::uint64_t events = 0;      // events processed in this call
  double time = 0.0;             // simulated time when the call returned
  std::string message;           // human-readable report for kCollapse, kStalled, kNoCollisions
  // For kCollapse: the grains involved and their collision rate. For
  // kStalled: the grains with the most events in the stalled window (most
  // first) and that window's pair collisions per unit time.
  std::vector<std::uint32_t> collapse_grains;
  double collapse_rate = 0.0;  // [1/time] collisions per unit time of the worst grain
};

// Cumulative counts since the engine was created (restored from checkpoints).
struct Counters {
  std::uint64_t events = 0;           // every event popped from the queue
  std::uint64_t collisions = 0;       // pair collisions
  std::uint64_t wall_collisions = 0;  // side walls, box walls, ceiling
  std::uint64_t sieve_reflections = 0;
  std::uint64_t sieve_escapes = 0;  // = injections
  std::uint64_t cell_crossings = 0;
  std::uint64_t stale_events = 0;  // pair events invalidated before they came due
  std::uint64_t samples = 0;
  std::uint64_t syncs = 0;
  std::uint64_t elastic_by_model = 0;  // collisions the collapse model made elastic
  double energy_dissipated = 0.0;      // [energy] pair + wall losses
  // [energy] what the collisions counted in elastic_by_model would have lost
  // at the scene's mu: sum of (1 - mu^2)/4 m ((v1 - v2).q)^2 over them. Next to
  // energy_dissipated it says how much dissipation the collapse model removed
  // (to first order: the trajectory itself differs once a collision is changed).
  double energy_kept_by_model = 0.0;
  // Injection rounds that found no room in the band (each followed by a wait
  // of the retry delay with the grain held outside the domain, docs/physics.md).
  std::uint64_t injection_waits = 0;
  // Resting grains (Scene::rest, docs/physics.md "Grains at rest"): what the
  // model did, so that its effect on the physics can be reported.
  std::uint64_t rest_sleeps = 0;   // grains put to sleep
  std::uint64_t rest_wakes = 0;    // grains woken
  std::uint64_t rest_bounces = 0;  // bounces of awake grains off resting ones (also in `collisions`)
  std::uint64_t rest_elastic = 0;  // of them, made elastic by rest.v_elastic (not by the collapse model)
  std::uint64_t rest_kicks = 0;    // obstacle rebounds (resting grains, floor, walls) raised to rest.v_min
  // [energy] kinetic energy set to 0 when grains fell asleep (each less than
  // m v_wake^2 / 2): removed besides the collisions' losses.
  double energy_removed_by_rest = 0.0;
  // [energy] kinetic energy added by the rebounds raised to rest.v_min.
  double energy_added_by_rest = 0.0;
  // [energy] what the bounces made elastic by rest.v_elastic would have lost
  // at the scene's mu: sum of m (1 - mu^2) vn^2 / 2 over them.
  double energy_kept_by_rest = 0.0;
  // [mass length/time] the weight carried statically by resting grains: the
  // integral over time of the sum over resting grains of m |g|.
  double rest_load_impulse = 0.0;
};

// What the collapse model (Scene::collapse_model) did between two readings of
// the counters: how far the restitution actually applied departs from the
// scene's mu. A model changes the physics by exactly this much, so every
// summary reports it.
struct GuardStats {
  std::uint64_t collisions = 0;        // pair collisions in the interval
  std::uint64_t elastic_by_model = 0;  // of them, made elastic by the collapse model
  double elastic_fraction = 0.0;       // elastic_by_model / collisions (0 when there were none)
  // Mean restitution actually applied: mu (1 - f) + 1 f, f = elastic_fraction.
  double effective_mu = 0.0;
  double energy_dissipated = 0.0;  // [energy] pair + wall losses in the interval
  double energy_kept = 0.0;        // [energy] losses the model prevented (Counters::energy_kept_by_model)
  // energy_kept / (energy_dissipated + energy_kept): the share of the
  // dissipation at the scene's mu that the model removed (0 when nothing was lost).
  double energy_kept_fraction = 0.0;
};
GuardStats guard_stats(const Scene& scene, const Counters& before, const Counters& after);

// The scene key that sets the model's strength and the advice for a run whose
// elastic_fraction exceeds `threshold`, as one sentence naming the scene file
// and the key to change; empty when the fraction is within the threshold.
std::string guard_warning(const Scene& scene, const GuardStats& stats, double threshold);

// "none", "tc", "threshold": the TOML spelling of collisions.collapse_model.
const char* collapse_model_name(CollapseModel model);

// Owned copy of the state (for snapshots, checkpoints and tests).
struct Snapshot {
  double time = 0.0;
  std::uint64_t collisions = 0;
  std::vector<Vec2> r, v;
  std::vector<double> radius, mass;
  std::vector<std::uint8_t> asleep;  // empty when the scene has no resting grains
  Sample view() const { return {time, collisions, r, v, radius, mass, asleep}; }
};

class EngineCore;       // the scene-specialised implementation (private)
struct CompressReport;  // granular/compress.hpp

class Engine {
 public:
  // Builds the initial state described by the scene (validated first).
  explicit Engine(const Scene& scene);
  // Builds an engine from an explicit initial state (ids = vector order).
  Engine(const Scene& scene, const std::vector<GrainState>& grains);
  ~Engine();
  Engine(Engine&&) noexcept;
  Engine& operator=(Engine&&) noexcept;

  const Scene& scene() const;
  // init.kind = "compress": what the growth reached (packing fraction,
  // reduced pressure, events); null for other starts and after a restore.
  const CompressReport* compress_report() const;

  // Observers are not owned; they must outlive their attachment.
  void attach(Observer* observer);
  void detach_all();

  // Schedule a Sample at every absolute time k * interval (k integer) after
  // now; 0 turns sampling off. Sample times never drift (they are computed
  // from k, not accumulated), and runs sampled with the same interval share
  // sample times.
  void set_sample_interval(double interval);

  RunResult run(const RunLimits& limits);

  double time() const;
  std::size_t grains() const;
  // energy_dissipated and energy_kept_by_model are compensated (Neumaier)
  // sums: their error does not grow with the number of terms.
  const Counters& counters() const;
  // Grains escaped through the sieve and waiting for room in the injection
  // band (held outside the domain; they count in grains()).
  std::size_t waiting_grains() const;
  // Scene::rest: grains resting now (velocity 0, out of the event queue).
  std::size_t resting_grains() const;
  // Scene::rest: whether the grain with this id rests now.
  bool resting(std::uint32_t id) const;
  Snapshot snapshot() const;      // every grain at the current time
  double kinetic_energy() const;  // [energy]
  Vec2 momentum() const;          // [mass length/time]
  // Grain area / domain area; chute: the area fraction in the bulk of the
  // column, grains with centres in [h/4, 3h/4], h = 90th percentile of heights.
  double packing_fraction() const;
  std::uint64_t state_hash() const;  // FNV-1a of the exact bits of the state

  // Every bit of the state (granular/engine_state.hpp), and an engine built
  // from such a state: a bit-identical continuation. `restore` checks the
  // state like a scene's initial state (sizes, indices, finite values, grains
  // inside the domain, no overlap beyond rounding, radii within the scene's
  // range) and throws std::runtime_error "WHERE: what is wrong". Checkpoint
  // files and streams are written and read by granular::io
  // (granular/checkpoint.hpp, granular/stream.hpp).
  EngineState capture_state() const;
  static Engine restore(const Scene& scene, EngineState state, const std::string& where);

 private:
  explicit Engine(std::unique_ptr<EngineCore> core);
  std::unique_ptr<EngineCore> core_;
  std::shared_ptr<const CompressReport> compress_report_;
};

}  // namespace granular
