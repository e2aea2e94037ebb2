// granular — the one interface through which the engine reports what happens.
//
// An observer declares the kinds of events it needs (wants()); the engine
// builds a record only when some attached observer wants that kind, and calls
// observers in the order they were attached, from one dispatch point.
#pragma once

#include <cstdint>

#include "granular/events.hpp"

namespace granular {

struct Scene;

enum EventMask : std::uint32_t {
  kNone = 0,
  kPairEvents = 1u << 0,
  kWallEvents = 1u << 1,
  kSieveEvents = 1u << 2,
  kInjectionEvents = 1u << 3,
  kSampleEvents = 1u << 4,
  kRestEvents = 1u << 5,  // RestChange (only scenes with rest.enabled emit them)
  kAllEvents = (1u << 6) - 1,
};

class Observer {
 public:
  virtual ~Observer() = default;

  // Which events this observer needs (a bitwise OR of EventMask values).
  virtual std::uint32_t wants() const = 0;

  // Called once when the observer is attached, with the scene and the state
  // at that moment (its time is the current simulated time).
  virtual void on_attach(const Scene& /*scene*/, const Sample& /*state*/) {}

  virtual void on_pair(const PairCollision& /*e*/) {}
  virtual void on_wall(const WallCollision& /*e*/) {}
  virtual void on_sieve(const SieveEvent& /*e*/) {}
  virtual void on_injection(const Injection& /*e*/) {}
  virtual void on_sample(const Sample& /*s*/) {}
  virtual void on_rest(const RestChange& /*e*/) {}

  // Called when a run() call returns (the state is at `time`).
  virtual void on_run_end(double /*time*/) {}
};

}  // namespace granular
