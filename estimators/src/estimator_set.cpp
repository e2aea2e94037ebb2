// EstimatorSet: many estimators as one observer, one kinematics layer per
// distinct grid and window set (the per-grain tracking is shared).
#include <stdexcept>

#include "granular/estimators/estimator.hpp"
#include "kinematics.hpp"

namespace granular::estimators {

EstimatorSet::EstimatorSet() = default;
EstimatorSet::~EstimatorSet() {
  for (auto& m : members_) m->feeder_ = nullptr;
}

Estimator& EstimatorSet::add(std::unique_ptr<Estimator> e) {
  if (!e) throw std::invalid_argument("EstimatorSet::add: null estimator");
  if (attached_) throw std::logic_error("EstimatorSet::add: add estimators before attaching the set");
  if (e->feeder_ != nullptr) throw std::logic_error("EstimatorSet::add: " + e->name() + " is already attached");
  if (!members_.empty() && scene_key(members_.front()->scene()) != scene_key(e->scene())) {
    throw std::invalid_argument("EstimatorSet::add: " + e->name() + " was built for another scene");
  }
  Kinematics* k = nullptr;
  for (auto& kin : kinematics_) {
    if (kin->matches(e->config())) k = kin.get();
  }
  if (k == nullptr) {
    kinematics_.push_back(std::make_unique<Kinematics>(e->scene(), e->config()));
    k = kinematics_.back().get();
  }
  k->add(e.get());
  members_.push_back(std::move(e));
  return *members_.back();
}

Estimator* EstimatorSet::find(std::string_view name) {
  for (auto& m : members_) {
    if (m->name() == name) return m.get();
  }
  return nullptr;
}

std::uint32_t EstimatorSet::wants() const {
  std::uint32_t w = 0;
  for (const auto& k : kinematics_) w |= k->wants();
  return w;
}

void EstimatorSet::on_attach(const Scene& scene, const Sample& state) {
  for (const auto& m : members_) {
    if (scene_key(scene) != scene_key(m->scene())) {
      throw std::invalid_argument(m->name() + ": attached to a scene other than the one it was built for");
    }
  }
  attached_ = true;
  for (auto& k : kinematics_) k->attach(state);
}
void EstimatorSet::on_pair(const PairCollision& e) {
  // The per-grain records of the two grains are cache misses in every layer
  // (they are indexed by grain id, in no spatial order): start them all first.
  for (const auto& k : kinematics_) k->prefetch(e);
  for (auto& k : kinematics_) k->pair(e);
}
void EstimatorSet::on_wall(const WallCollision& e) {
  for (auto& k : kinematics_) k->wall(e);
}
void EstimatorSet::on_sieve(const SieveEvent& e) {
  for (auto& k : kinematics_) k->sieve(e);
}
void EstimatorSet::on_injection(const Injection& e) {
  for (auto& k : kinematics_) k->injection(e);
}
void EstimatorSet::on_rest(const RestChange& e) {
  for (auto& k : kinematics_) k->rest(e);
}
void EstimatorSet::on_sample(const Sample& s) {
  for (auto& k : kinematics_) k->sample(s);
}
double EstimatorSet::sample_interval() const {
  double dt = 0.0;
  for (const auto& m : members_) {
    const double d = m->sample_interval();
    if (d > 0.0 && (dt == 0.0 || d < dt)) dt = d;
  }
  return dt;
}
void EstimatorSet::on_run_end(double time) {
  for (auto& k : kinematics_) k->run_end(time);
  for (auto& m : members_) m->touch();
}

}  // namespace granular::estimators
