// granular — the one place observers are called from.
//
// A Dispatch holds a set of observers sorted once, by their wants() masks,
// into one list per event kind, and delivers events to them: each kind only
// to the observers that want it, in the order they were added; on_attach and
// on_run_end to every observer. The engine, both replay strategies of the
// stream reader (granular/stream.hpp) and EventLog::replay deliver through
// it, so an observer sees the same calls whichever of them feeds it.
//
// The emit functions are inline: the engine's event loop asks wants_pair()
// (one load and compare) before building a record and then loops over the
// list, the same code as a hand-written list.
#pragma once

#include <cstdint>
#include <initializer_list>
#include <utility>
#include <vector>

#include "granular/events.hpp"
#include "granular/observer.hpp"

namespace granular {

// The one rule for sorting items into per-kind lists by a mask: `item` goes
// to every list whose bit is set in `mask`, after the items already there
// (so each list keeps the order of addition). Dispatch sorts observers by
// wants() with it; the estimators' kinematics layer sorts estimators by the
// derived quantities they need.
template <typename T>
void add_by_mask(T* item, std::uint32_t mask, std::initializer_list<std::pair<std::uint32_t, std::vector<T*>*>> lists) {
  for (const auto& [bit, list] : lists) {
    if (mask & bit) list->push_back(item);
  }
}

class Dispatch {
 public:
  Dispatch() = default;
  // Adds every observer of `observers` in order; throws std::invalid_argument
  // naming `who` for a null one.
  explicit Dispatch(const std::vector<Observer*>& observers, const char* who = "Dispatch");

  // Adds `o` (its wants() is read now, once); throws std::invalid_argument
  // naming `who` when `o` is null.
  void add(Observer* o, const char* who = "Dispatch");
  void clear();

  const std::vector<Observer*>& all() const { return all_; }
  bool empty() const { return all_.empty(); }
  // The union of the observers' masks: which records anyone wants built.
  std::uint32_t mask() const { return mask_; }

  bool wants_pair() const { return !pair_.empty(); }
  bool wants_wall() const { return !wall_.empty(); }
  bool wants_sieve() const { return !sieve_.empty(); }
  bool wants_injection() const { return !injection_.empty(); }
  bool wants_sample() const { return !sample_.empty(); }
  bool wants_rest() const { return !rest_.empty(); }

  void attach(const Scene& scene, const Sample& state) const {
    for (Observer* o : all_) o->on_attach(scene, state);
  }
  void pair(const PairCollision& e) const {
    for (Observer* o : pair_) o->on_pair(e);
  }
  void wall(const WallCollision& e) const {
    for (Observer* o : wall_) o->on_wall(e);
  }
  void sieve(const SieveEvent& e) const {
    for (Observer* o : sieve_) o->on_sieve(e);
  }
  void injection(const Injection& e) const {
    for (Observer* o : injection_) o->on_injection(e);
  }
  void sample(const Sample& s) const {
    for (Observer* o : sample_) o->on_sample(s);
  }
  void rest(const RestChange& e) const {
    for (Observer* o : rest_) o->on_rest(e);
  }
  void run_end(double time) const {
    for (Observer* o : all_) o->on_run_end(time);
  }

 private:
  std::vector<Observer*> all_, pair_, wall_, sieve_, injection_, sample_, rest_;
  std::uint32_t mask_ = kNone;
};

}  // namespace granular
