#include "granular/dispatch.hpp"

#include <stdexcept>
#include <string>

namespace granular {

Dispatch::Dispatch(const std::vector<Observer*>& observers, const char* who) {
  for (Observer* o : observers) add(o, who);
}

void Dispatch::add(Observer* o, const char* who) {
  if (o == nullptr) throw std::invalid_argument(std::string(who) + ": observer is null");
  const std::uint32_t w = o->wants();
  all_.push_back(o);
  mask_ |= w;
  add_by_mask(o, w,
              {{kPairEvents, &pair_},
               {kWallEvents, &wall_},
               {kSieveEvents, &sieve_},
               {kInjectionEvents, &injection_},
               {kSampleEvents, &sample_},
               {kRestEvents, &rest_}});
}

void Dispatch::clear() {
  all_.clear();
  pair_.clear();
  wall_.clear();
  sieve_.clear();
  injection_.clear();
  sample_.clear();
  rest_.clear();
  mask_ = kNone;
}

}  // namespace granular
