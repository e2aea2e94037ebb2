// granular estimators — an in-memory recording of a run that replays into
// observers: the state at attach, every event and scheduled sample in order,
// and every run end.
// Replaying delivers copies of the very records the engine built, so an
// estimator fed by replay() ends with exactly the sums (every bit) of one
// attached to the engine. For runs too long to keep in memory, record to an
// HDF5 event stream instead (granular/stream.hpp).
#pragma once

#include <cstdint>
#include <variant>
#include <vector>

#include "granular/engine.hpp"
#include "granular/observer.hpp"
#include "granular/scene.hpp"

namespace granular::estimators {

class EventLog final : public Observer {
 public:
  std::uint32_t wants() const override {
    return kPairEvents | kWallEvents | kSieveEvents | kInjectionEvents | kSampleEvents | kRestEvents;
  }
  void on_attach(const Scene& scene, const Sample& state) override;
  void on_pair(const PairCollision& e) override { events_.emplace_back(e); }
  void on_wall(const WallCollision& e) override { events_.emplace_back(e); }
  void on_sieve(const SieveEvent& e) override { events_.emplace_back(e); }
  void on_injection(const Injection& e) override { events_.emplace_back(e); }
  void on_rest(const RestChange& e) override { events_.emplace_back(e); }
  void on_sample(const Sample& s) override;  // a copy (only if the engine schedules samples)
  void on_run_end(double time) override { events_.emplace_back(RunEnd{time}); }

  // Delivers on_attach, the events, the samples and the run ends to `observer` (each kind
  // only if the observer wants it; run ends always).
  void replay(Observer& observer) const;

  std::size_t events() const { return events_.size(); }
  const Scene& scene() const { return scene_; }
  const Snapshot& initial_state() const { return state_; }

 private:
  struct RunEnd {
    double time;
  };
  using Event = std::variant<PairCollision, WallCollision, SieveEvent, Injection, RestChange, RunEnd, Snapshot>;
  Scene scene_;
  Snapshot state_;
  std::vector<Event> events_;
};

}  // namespace granular::estimators
