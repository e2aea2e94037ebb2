#include "granular/estimators/sums.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "granular/estimators/grid.hpp"

namespace granular::estimators {

int Layout::add(std::string name, Site site, int components, std::string unit, std::string description, bool optional) {
  Field f;
  f.optional = optional;
  f.name = std::move(name);
  f.site = site;
  f.components = components;
  f.unit = std::move(unit);
  f.description = std::move(description);
  f.offset = record_[static_cast<int>(site)];
  record_[static_cast<int>(site)] += components;
  fields_.push_back(std::move(f));
  return fields_.back().offset;
}

void Sums::fetch(std::int64_t k) {
  auto it = windows_.find(k);
  if (it == windows_.end()) {
    const std::size_t bytes = shape_.size() * sizeof(double);
    if (bytes > 0 && (windows_.size() + 1) > kWindowSumsBudget / bytes) {
      throw std::length_error("per-window sums over the memory budget of 2 GiB: " +
                              std::to_string(windows_.size() + 1) + " windows of " + std::to_string(bytes) +
                              " bytes (use a longer --set window=... or fewer "
                              "--set cells=...)");
    }
    Block b;
    b.data.assign(shape_.size(), 0.0);
    it = windows_.emplace(k, std::move(b)).first;
  }
  cached_k_ = k;
  cached_block_ = &it->second;
  cached_ = it->second.data.data();
}

void Sums::add_observed_interval(double ta, double tb, double t0, double window) {
  if (!(tb > ta)) return;
  std::int64_t k = window_of(ta, t0, window);
  double a = ta;
  while (a < tb) {
    const double edge = t0 + static_cast<double>(k + 1) * window;
    const double b = std::min(tb, edge);
    if (b > a) add_observed(k, b - a);
    a = std::max(b, a);
    ++k;
    if (edge >= tb) break;
  }
}

void Sums::add(const Sums& other) {
  if (!(other.shape_ == shape_)) throw std::logic_error("Sums::add: shapes differ");
  for (const auto& [k, b] : other.windows_) {
    auto it = windows_.find(k);
    if (it == windows_.end()) {
      windows_.emplace(k, b);
      continue;
    }
    Block& mine = it->second;
    for (std::size_t i = 0; i < mine.data.size(); ++i) mine.data[i] += b.data[i];
    mine.observed += b.observed;
  }
  invalidate();
}

Block Sums::total() const {
  Block t;
  t.data.assign(shape_.size(), 0.0);
  for (const auto& [k, b] : windows_) {
    for (std::size_t i = 0; i < t.data.size(); ++i) t.data[i] += b.data[i];
    t.observed += b.observed;
  }
  return t;
}

double Sums::observed() const {
  double s = 0.0;
  for (const auto& [k, b] : windows_) s += b.observed;
  return s;
}

}  // namespace granular::estimators
