// granular estimators — raw sums per time window.
//
// An estimator's state is raw sums only (counts, integrals over time, sums of
// weights and weighted values), never running means, so that merging two
// states is an addition and equals having fed one estimator both inputs.
// The sums are kept per time window k (grid.hpp), each window holding
//   - one record of `cell` fields per grid cell,
//   - one record of `rare` cell fields per grid cell: sums touched only by rare
//     events (walls, sieve, injections), kept apart so that they do not share
//     cache lines with the sums every collision touches,
//   - one record of `xface` / `yface` fields per face,
//   - one record of `window` fields,
//   - the observed time of the window (the part of [t0 + k w, t0 + (k+1) w)
//     during which the estimator was attached, summed over merged inputs).
// The Layout names every field, its site, its number of components, its unit
// and its meaning; it is also what the state arrays in files are named after.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace granular::estimators {

enum class Site : std::uint8_t { kCell = 0, kXFace = 1, kYFace = 2, kWindow = 3, kRareCell = 4 };

struct Field {
  std::string name;
  Site site = Site::kCell;
  int components = 1;
  std::string unit;
  std::string description;
  int offset = 0;  // within the site's record
  // Added after results files were first written: a stored state without it
  // reads as zeros (the estimator's older files did not book it).
  bool optional = false;
};

class Layout {
 public:
  // Appends a field; returns its offset within its site's record.
  int add(std::string name, Site site, int components, std::string unit, std::string description,
          bool optional = false);
  const std::vector<Field>& fields() const { return fields_; }
  int record(Site site) const { return record_[static_cast<int>(site)]; }

 private:
  std::vector<Field> fields_;
  int record_[5] = {0, 0, 0, 0, 0};
};

// The sums of one window, or of many windows added together.
struct Block {
  std::vector<double> data;  // [cells][xfaces][yfaces][window][rare cells] records
  double observed = 0.0;     // [time]
};

// Offsets of the four sites within a Block for one grid and layout.
struct BlockShape {
  int cells = 0, xfaces = 0, yfaces = 0;
  int cell_record = 0, xface_record = 0, yface_record = 0, window_record = 0, rare_record = 0;
  std::size_t cell_base() const { return 0; }
  std::size_t xface_base() const { return static_cast<std::size_t>(cells) * cell_record; }
  std::size_t yface_base() const { return xface_base() + static_cast<std::size_t>(xfaces) * xface_record; }
  std::size_t window_base() const { return yface_base() + static_cast<std::size_t>(yfaces) * yface_record; }
  std::size_t rare_base() const { return window_base() + static_cast<std::size_t>(window_record); }
  std::size_t size() const { return rare_base() + static_cast<std::size_t>(cells) * rare_record; }
  bool operator==(const BlockShape&) const = default;
};

// Read-only view of one Block (a window's sums or a total).
class Totals {
 public:
  Totals(const BlockShape& shape, const Block& block) : shape_(&shape), block_(&block) {}
  const double* cell(int c) const {
    return block_->data.data() + shape_->cell_base() + std::size_t(c) * shape_->cell_record;
  }
  const double* xface(int f) const {
    return block_->data.data() + shape_->xface_base() + std::size_t(f) * shape_->xface_record;
  }
  const double* yface(int f) const {
    return block_->data.data() + shape_->yface_base() + std::size_t(f) * shape_->yface_record;
  }
  const double* window() const { return block_->data.data() + shape_->window_base(); }
  const double* rare(int c) const {
    return block_->data.data() + shape_->rare_base() + std::size_t(c) * shape_->rare_record;
  }
  double duration() const { return block_->observed; }  // [time] observed time
  const BlockShape& shape() const { return *shape_; }

 private:
  const BlockShape* shape_;
  const Block* block_;
};

// [bytes] the most one estimator's per-window sums may hold: a window so
// short that its windows would need more is refused (Sums::fetch throws
// std::length_error naming the window; tools refuse it at load when the run's
// length is known). docs/reliability.md.
inline constexpr std::size_t kWindowSumsBudget = std::size_t{2} << 30;  // 2 GiB

class Sums {
 public:
  Sums() = default;
  explicit Sums(const BlockShape& shape) : shape_(shape) {}
  Sums(const Sums& o) : shape_(o.shape_), windows_(o.windows_) {}
  Sums& operator=(const Sums& o) {
    if (this == &o) return *this;
    shape_ = o.shape_;
    windows_ = o.windows_;
    cached_k_ = kNoWindow;
    cached_ = nullptr;
    return *this;
  }
  Sums(Sums&& o) noexcept : shape_(o.shape_), windows_(std::move(o.windows_)) { o.invalidate(); }
  Sums& operator=(Sums&& o) noexcept {
    if (this == &o) return *this;  // a self-move would empty windows_ (and invalidate both views of one object)
    shape_ = o.shape_;
    windows_ = std::move(o.windows_);
    invalidate();
    o.invalidate();
    return *this;
  }

  // Pointers to the record of a site in window k (the window is created,
  // zeroed, on first use).
  double* cell(std::int64_t k, int c) { return at(k) + shape_.cell_base() + std::size_t(c) * shape_.cell_record; }
  double* xface(std::int64_t k, int f) { return at(k) + shape_.xface_base() + std::size_t(f) * shape_.xface_record; }
  double* yface(std::int64_t k, int f) { return at(k) + shape_.yface_base() + std::size_t(f) * shape_.yface_record; }
  double* window(std::int64_t k) { return at(k) + shape_.window_base(); }
  double* rare(std::int64_t k, int c) { return at(k) + shape_.rare_base() + std::size_t(c) * shape_.rare_record; }
  void add_observed(std::int64_t k, double dt) {
    at(k);
    cached_block_->observed += dt;
  }
  // Adds the observed time of [ta, tb] to the windows it overlaps.
  void add_observed_interval(double ta, double tb, double t0, double window);

  void add(const Sums& other);  // window by window; shapes must match
  void clear() {
    windows_.clear();
    invalidate();
  }
  Block total() const;  // every window added together
  const std::map<std::int64_t, Block>& windows() const { return windows_; }
  std::map<std::int64_t, Block>& windows() {
    invalidate();
    return windows_;
  }
  const BlockShape& shape() const { return shape_; }
  double observed() const;  // [time] summed over windows

 private:
  static constexpr std::int64_t kNoWindow = INT64_MIN;
  double* at(std::int64_t k) {
    if (k != cached_k_) fetch(k);
    return cached_;
  }
  void fetch(std::int64_t k);
  void invalidate() {
    cached_k_ = kNoWindow;
    cached_ = nullptr;
    cached_block_ = nullptr;
  }
  BlockShape shape_;
  std::map<std::int64_t, Block> windows_;
  std::int64_t cached_k_ = kNoWindow;
  double* cached_ = nullptr;
  Block* cached_block_ = nullptr;
};

}  // namespace granular::estimators
