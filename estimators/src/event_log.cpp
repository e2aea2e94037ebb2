#include "granular/estimators/event_log.hpp"

#include "granular/dispatch.hpp"

namespace granular::estimators {

void EventLog::on_attach(const Scene& scene, const Sample& s) {
  scene_ = scene;
  state_.time = s.time;
  state_.collisions = s.collisions;
  state_.r.assign(s.r.begin(), s.r.end());
  state_.v.assign(s.v.begin(), s.v.end());
  state_.radius.assign(s.radius.begin(), s.radius.end());
  state_.mass.assign(s.mass.begin(), s.mass.end());
  state_.asleep.assign(s.asleep.begin(), s.asleep.end());
  events_.clear();
}

void EventLog::on_sample(const Sample& s) {
  Snapshot c;
  c.time = s.time;
  c.collisions = s.collisions;
  c.r.assign(s.r.begin(), s.r.end());
  c.v.assign(s.v.begin(), s.v.end());
  c.radius.assign(s.radius.begin(), s.radius.end());
  c.mass.assign(s.mass.begin(), s.mass.end());
  c.asleep.assign(s.asleep.begin(), s.asleep.end());
  events_.emplace_back(std::move(c));
}

void EventLog::replay(Observer& o) const {
  const Dispatch d({&o}, "EventLog::replay");
  d.attach(scene_, state_.view());
  for (const Event& e : events_) {
    if (const auto* p = std::get_if<PairCollision>(&e)) {
      d.pair(*p);
    } else if (const auto* wc = std::get_if<WallCollision>(&e)) {
      d.wall(*wc);
    } else if (const auto* s = std::get_if<SieveEvent>(&e)) {
      d.sieve(*s);
    } else if (const auto* in = std::get_if<Injection>(&e)) {
      d.injection(*in);
    } else if (const auto* rc = std::get_if<RestChange>(&e)) {
      d.rest(*rc);
    } else if (const auto* sn = std::get_if<Snapshot>(&e)) {
      d.sample(sn->view());
    } else {
      d.run_end(std::get<RunEnd>(e).time);
    }
  }
}

}  // namespace granular::estimators
