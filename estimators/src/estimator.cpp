// The Estimator base: sums, snapshot, merge, reset, state arrays, and results
// with error bars from block averaging of jackknife influence series.
//
// Error bars. A result f is a function of the sums S = sum_k S_k over windows
// k = 1..n. Its per-window influence x_k = (n - 1) (f(S) - f(S - S_k)) (for a
// time average f = sum_k a_k / n this is exactly a_k - mean) is a series whose
// mean-square / n is the jackknife variance of f; correlations between
// windows are then handled by blocking that series (blocking.hpp). For ratio
// estimators (a sum divided by an observed time or by a count) this is the
// delta method with the exact weights of each window.
#include "granular/estimators/estimator.hpp"

#include "granular/estimators/option_keys.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>

#include "granular/estimators/blocking.hpp"
#include "granular/estimators/option_keys.hpp"
#include "kinematics.hpp"

namespace granular::estimators {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

BlockShape make_shape(const Grid& g, const Layout& l) {
  BlockShape s;
  s.cells = g.cells();
  s.xfaces = g.xfaces();
  s.yfaces = g.yfaces();
  s.cell_record = l.record(Site::kCell);
  s.xface_record = l.record(Site::kXFace);
  s.yface_record = l.record(Site::kYFace);
  s.window_record = l.record(Site::kWindow);
  s.rare_record = l.record(Site::kRareCell);
  return s;
}

// Dimensions of one window's worth of a field (without the window axis).
std::vector<std::size_t> site_dims(const Grid& g, const Field& f) {
  std::vector<std::size_t> d;
  switch (f.site) {
    case Site::kCell:
    case Site::kRareCell:
      d = {std::size_t(g.ny), std::size_t(g.nx)};
      break;
    case Site::kXFace:
      d = {std::size_t(g.ny), std::size_t(g.nx + 1)};
      break;
    case Site::kYFace:
      d = {std::size_t(g.ny + 1), std::size_t(g.nx)};
      break;
    case Site::kWindow:
      break;
  }
  if (f.components > 1) d.push_back(std::size_t(f.components));
  return d;
}

// The axis names of a state field: window, then the site's grid axes (y, x
// for cells; the face lines for faces), then component.
std::vector<std::string> site_axis_names(const Field& f) {
  std::vector<std::string> d = {"window"};
  switch (f.site) {
    case Site::kCell:
    case Site::kRareCell:
      d.insert(d.end(), {"y", "x"});
      break;
    case Site::kXFace:
      d.insert(d.end(), {"y", "x_face"});
      break;
    case Site::kYFace:
      d.insert(d.end(), {"y_face", "x"});
      break;
    case Site::kWindow:
      break;
  }
  if (f.components > 1) d.push_back("component");
  return d;
}

std::size_t site_count(const BlockShape& s, Site site) {
  switch (site) {
    case Site::kCell:
    case Site::kRareCell:
      return std::size_t(s.cells);
    case Site::kXFace:
      return std::size_t(s.xfaces);
    case Site::kYFace:
      return std::size_t(s.yfaces);
    case Site::kWindow:
      return 1;
  }
  return 0;
}

std::size_t site_base(const BlockShape& s, Site site) {
  switch (site) {
    case Site::kCell:
      return s.cell_base();
    case Site::kXFace:
      return s.xface_base();
    case Site::kYFace:
      return s.yface_base();
    case Site::kWindow:
      return s.window_base();
    case Site::kRareCell:
      return s.rare_base();
  }
  return 0;
}

std::size_t site_record(const BlockShape& s, Site site) {
  switch (site) {
    case Site::kCell:
      return std::size_t(s.cell_record);
    case Site::kXFace:
      return std::size_t(s.xface_record);
    case Site::kYFace:
      return std::size_t(s.yface_record);
    case Site::kWindow:
      return std::size_t(s.window_record);
    case Site::kRareCell:
      return std::size_t(s.rare_record);
  }
  return 0;
}

}  // namespace

Estimator::Estimator(std::string name, const Scene& scene, CommonConfig config, Layout layout, OptionList options)
    : name_(std::move(name)),
      scene_(scene),
      config_(std::move(config)),
      options_(std::move(options)),
      layout_(std::move(layout)),
      shape_(make_shape(config_.grid, layout_)),
      sums_(shape_) {}

// The config is settled here too (idempotent for one parse_common gave), so
// that a CommonConfig built in code gets the scene's grid and its rules.
Estimator::Estimator(std::string name, const Scene& scene, CommonConfig config, Layout layout)
    : Estimator(name, scene, settled(common_keys(), name, scene, config), std::move(layout),
                common_keys().list(settled(common_keys(), name, scene, config))) {}

Estimator::~Estimator() = default;

// --- the framework ---------------------------------------------------------------------

Sums Estimator::snapshot() const {
  Sums s = sums_;
  if (feeder_ != nullptr) feeder_->pending(*this, s);
  return s;
}

double Estimator::observed_time() const { return snapshot().observed(); }

void Estimator::merge(const Estimator& other) {
  if (other.name_ != name_) throw MergeError("cannot merge estimator " + other.name_ + " into " + name_);
  if (scene_key(other.scene_) != scene_key(scene_)) {
    throw MergeError(name_ + ": cannot merge results of different scenes (" + scene_key(scene_) + " vs " +
                     scene_key(other.scene_) + ")");
  }
  const Options a = options(), b = other.options();
  for (const auto& [key, value] : a) {
    auto it = b.find(key);
    const std::string theirs = it == b.end() ? std::string("(unset)") : it->second;
    if (theirs != value) {
      throw MergeError(name_ + ": cannot merge: " + key + " = " + value + " here but " + theirs + " in the other");
    }
  }
  for (const auto& [key, value] : b) {
    if (!a.count(key)) throw MergeError(name_ + ": cannot merge: option " + key + " set only in the other");
  }
  if (!(other.shape_ == shape_)) throw MergeError(name_ + ": cannot merge: state layouts differ");
  const Sums theirs = other.snapshot();
  sums_.add(theirs);
  merge_extra(other);
  touch();
}

double Estimator::now() const { return feeder_ != nullptr && feeder_->active() ? feeder_->now() : kNaN; }

void Estimator::reset() {
  const bool live = feeder_ != nullptr && feeder_->active();
  if (live) feeder_->flush_all();  // what the grains summed so far belongs to before the reset
  sums_.clear();
  reset_extra();
  since_ = live ? feeder_->now() : kNaN;
  if (live) feeder_->note_since(since_);
  touch();
}

std::vector<NamedArray> Estimator::state() const {
  const Sums s = snapshot();
  const auto& windows = s.windows();
  const std::size_t nw = windows.size();
  std::vector<NamedArray> out;
  std::vector<std::int64_t> index;
  std::vector<double> observed;
  for (const auto& [k, b] : windows) {
    index.push_back(k);
    observed.push_back(b.observed);
  }
  out.push_back(make_int_array("window_index", Shape({nw}, {"window"}), index, "",
                               "window k covers [t0 + k window, t0 + (k+1) window)"));
  out.push_back(make_array("observed_time", Shape({nw}, {"window"}), observed, "time",
                           "time observed in the window, summed over merged inputs"));
  for (const Field& f : layout_.fields()) {
    std::vector<std::size_t> dims = site_dims(config_.grid, f);
    dims.insert(dims.begin(), nw);
    const std::size_t count = site_count(shape_, f.site), base = site_base(shape_, f.site),
                      rec = site_record(shape_, f.site);
    std::vector<double> data;
    data.reserve(nw * count * std::size_t(f.components));
    for (const auto& [k, b] : windows) {
      for (std::size_t e = 0; e < count; ++e) {
        const double* p = b.data.data() + base + e * rec + std::size_t(f.offset);
        for (int c = 0; c < f.components; ++c) data.push_back(p[c]);
      }
    }
    out.push_back(make_array(f.name, Shape(dims, site_axis_names(f)), std::move(data), f.unit, f.description));
  }
  for (NamedArray& a : extra_state()) {
    if (find_array_or_null(out, a.name) != nullptr) {
      throw std::logic_error(name_ + ": extra state array " + a.name + " clashes with a sums field");
    }
    out.push_back(std::move(a));
  }
  return out;
}

namespace {

// A stored state array against the one this estimator writes: the same kind
// of values (integer or floating-point, 64-bit), the same rank, and (sums and
// raw samples, which are finite by construction) every value finite. What an
// array holds beyond that is checked by its reader.
void check_stored_array(const std::string& est, const NamedArray& got, const NamedArray& want, bool finite) {
  const std::string at = est + ": state: " + got.name;
  if (got.integer != want.integer) {
    throw std::invalid_argument(at + " is stored as " + (got.integer ? "integers" : "floating-point values") +
                                ", expected " + (want.integer ? "integers" : "floating-point values"));
  }
  if (got.stored_bits != 0 && got.stored_bits != 64) {
    throw std::invalid_argument(at + " is stored as " + std::to_string(got.stored_bits) + "-bit values, expected 64");
  }
  if (got.shape.size() != want.shape.size()) {
    throw std::invalid_argument(at + " has " + std::to_string(got.shape.size()) + " dimensions, expected " +
                                std::to_string(want.shape.size()));
  }
  for (std::size_t k = 0; finite && k < got.f64.size(); ++k) {
    if (!std::isfinite(got.f64[k])) {
      throw std::invalid_argument(at + "[" + std::to_string(k) + "] is not finite");
    }
  }
}

// The stored array of field f, or for an optional field that an older file
// lacks, `zeros` filled with zeros of shape dims.
const NamedArray& field_array(const std::vector<NamedArray>& arrays, const Field& f,
                              const std::vector<std::size_t>& dims, NamedArray& zeros) {
  const NamedArray* a = find_array_or_null(arrays, f.name);
  if (a != nullptr || !f.optional) return a != nullptr ? *a : find_array(arrays, f.name);
  std::size_t n = 1;
  for (const std::size_t d : dims) n *= d;
  zeros.name = f.name;
  zeros.shape = dims;
  zeros.f64.assign(n, 0.0);
  return zeros;
}

}  // namespace

void Estimator::load_state(const std::vector<NamedArray>& arrays) {
  for (const NamedArray& want : state()) {
    bool sum = want.name == "observed_time" || want.name.rfind("raw_", 0) == 0;
    for (const Field& f : layout_.fields()) sum = sum || f.name == want.name;
    if (const NamedArray* got = find_array_or_null(arrays, want.name)) check_stored_array(name_, *got, want, sum);
  }
  const NamedArray& index = find_array(arrays, "window_index");
  const NamedArray& observed = find_array(arrays, "observed_time");
  const std::size_t nw = index.size();
  if (!index.integer || observed.integer || observed.size() != nw) {
    throw std::invalid_argument(name_ + ": state: window_index and observed_time do not match");
  }
  // A window's start time t0 + k * window must be exact in a double (|k| < 2^53).
  // Its observed time is >= 0 and finite; it may exceed the window's length,
  // since merged replicas add their observed times window by window.
  for (std::size_t w = 0; w < nw; ++w) {
    const std::int64_t k = index.i64[w];
    if (k <= -(std::int64_t{1} << 53) || k >= (std::int64_t{1} << 53)) {
      throw std::invalid_argument(name_ + ": state: window_index[" + std::to_string(w) + "] = " + std::to_string(k) +
                                  " is out of range (|index| < 2^53)");
    }
    const double o = observed.f64[w];
    if (!(o >= 0.0) || !std::isfinite(o)) {
      throw std::invalid_argument(name_ + ": state: observed_time[" + std::to_string(w) + "] = " + std::to_string(o) +
                                  " is negative or not finite");
    }
  }
  Sums s(shape_);
  auto& windows = s.windows();
  for (std::size_t w = 0; w < nw; ++w) {
    Block b;
    b.data.assign(shape_.size(), 0.0);
    b.observed = observed.f64.at(w);
    if (!windows.emplace(index.i64[w], std::move(b)).second) {
      throw std::invalid_argument(name_ + ": state: window " + std::to_string(index.i64[w]) + " appears twice");
    }
  }
  NamedArray zeros;
  for (const Field& f : layout_.fields()) {
    std::vector<std::size_t> dims = site_dims(config_.grid, f);
    dims.insert(dims.begin(), nw);
    const NamedArray& a = field_array(arrays, f, dims, zeros);
    if (a.integer || a.shape != dims) {
      throw std::invalid_argument(name_ + ": state: " + f.name + " has the wrong shape for this grid");
    }
    const std::size_t count = site_count(shape_, f.site), base = site_base(shape_, f.site),
                      rec = site_record(shape_, f.site);
    std::size_t i = 0;
    for (auto& [k, b] : windows) {
      for (std::size_t e = 0; e < count; ++e) {
        double* p = b.data.data() + base + e * rec + std::size_t(f.offset);
        for (int c = 0; c < f.components; ++c) p[c] = a.f64[i++];
      }
    }
  }
  // The grains' mass in all cells together, integrated over a window, cannot
  // exceed the total mass times the time observed (each grain is in at most
  // one cell at a time).
  if (const NamedArray* mt = find_array_or_null(arrays, "mass_time"); mt != nullptr && nw > 0) {
    const std::size_t per_window = mt->size() / nw;
    const double total_mass = static_cast<double>(scene_.grains) * scene_.mass;
    for (std::size_t w = 0; w < nw; ++w) {
      double sum = 0.0;
      for (std::size_t k = 0; k < per_window; ++k) sum += mt->f64[w * per_window + k];
      if (sum > total_mass * observed.f64[w] * (1 + 1e-9) + 1e-300) {
        throw std::invalid_argument(name_ + ": state: mass_time of window " + std::to_string(index.i64[w]) +
                                    " sums to " + std::to_string(sum) +
                                    ", more than the total mass times the time observed (" +
                                    std::to_string(total_mass * observed.f64[w]) + ")");
      }
    }
  }
  load_extra_state(arrays);
  sums_ = std::move(s);
  touch();
}

std::vector<NamedArray> Estimator::values() const {
  const Sums s = snapshot();
  const Block total = s.total();
  std::vector<NamedArray> v = evaluate(Totals(shape_, total));
  v.push_back(make_scalar("observed", total.observed, "time", "observed time (all windows)"));
  return v;
}

const std::vector<NamedArray>& Estimator::results() const {
  if (results_valid_) return results_;
  const Sums s = snapshot();
  const Block total = s.total();
  std::vector<NamedArray> out = evaluate(Totals(shape_, total));
  std::vector<const Block*> ws;
  for (const auto& [k, b] : s.windows()) {
    if (b.observed > 0.0) ws.push_back(&b);
  }
  const std::size_t n = ws.size();
  std::vector<std::size_t> stat;  // indices into out
  std::vector<std::size_t> offset;
  std::size_t comps = 0;
  for (std::size_t a = 0; a < out.size(); ++a) {
    if (!out[a].statistical || out[a].integer) continue;
    stat.push_back(a);
    offset.push_back(comps);
    comps += out[a].size();
  }
  std::vector<float> x;  // [window][component] influence series
  if (n >= 2 && comps > 0) {
    x.assign(n * comps, 0.0f);
    Block loo;
    loo.data.resize(total.data.size());
    const double scale = static_cast<double>(n - 1);
    for (std::size_t k = 0; k < n; ++k) {
      for (std::size_t i = 0; i < loo.data.size(); ++i) loo.data[i] = total.data[i] - ws[k]->data[i];
      loo.observed = total.observed - ws[k]->observed;
      const std::vector<NamedArray> v = evaluate(Totals(shape_, loo));
      for (std::size_t s_i = 0; s_i < stat.size(); ++s_i) {
        const NamedArray& base = out[stat[s_i]];
        const NamedArray& other = v.at(stat[s_i]);
        for (std::size_t c = 0; c < base.size(); ++c) {
          x[k * comps + offset[s_i] + c] = static_cast<float>(scale * (base.f64[c] - other.f64[c]));
        }
      }
    }
  }
  std::vector<double> series(n);
  for (std::size_t s_i = 0; s_i < stat.size(); ++s_i) {
    const NamedArray base = out[stat[s_i]];
    const std::size_t m = base.size();
    std::vector<double> err(m, kNaN), tau(m, kNaN);
    std::vector<std::int64_t> conv(m, 0);
    if (n >= 2) {
      for (std::size_t c = 0; c < m; ++c) {
        for (std::size_t k = 0; k < n; ++k) series[k] = x[k * comps + offset[s_i] + c];
        const BlockingResult r = block_average(series);
        err[c] = std::isfinite(base.f64[c]) ? r.error : kNaN;
        tau[c] = r.tau_int * config_.window;
        conv[c] = (r.converged && std::isfinite(err[c])) ? 1 : 0;
      }
    }
    const Shape labelled(base.shape, base.dims, base.components);
    out.push_back(make_array(base.name + "_err", labelled, std::move(err), base.unit,
                             "standard error of " + base.name + " (block averaging over windows)"));
    out.push_back(make_array(base.name + "_tau", labelled, std::move(tau), "time",
                             "integrated autocorrelation time of " + base.name + " (from the chosen blocking level)"));
    out.push_back(make_int_array(base.name + "_converged", labelled, std::move(conv), "",
                                 "1: the blocking test passed with >= 8 blocks; 0: run too short for " + base.name));
  }
  out.push_back(make_scalar("observed", total.observed, "time", "observed time (all windows)"));
  out.push_back(make_int_array("windows", {}, {static_cast<std::int64_t>(n)}, "",
                               "windows with observed time > 0 (the block analysis series length)"));
  results_ = std::move(out);
  results_valid_ = true;
  return results_;
}

std::vector<NamedArray> Estimator::grid_arrays() const {
  const Grid& g = config_.grid;
  std::vector<double> x(g.nx), y(g.ny), xf(g.nx + 1), yf(g.ny + 1);
  for (int i = 0; i < g.nx; ++i) x[i] = g.x_centre(i);
  for (int i = 0; i < g.ny; ++i) y[i] = g.y_centre(i);
  for (int i = 0; i <= g.nx; ++i) xf[i] = g.x_line(i);
  for (int i = 0; i <= g.ny; ++i) yf[i] = g.y_line(i);
  std::vector<NamedArray> out;
  out.push_back(make_array("x", Shape({std::size_t(g.nx)}, {"x"}), x, "length", "cell centres along x"));
  out.push_back(make_array("y", Shape({std::size_t(g.ny)}, {"y"}), y, "length", "cell centres along y"));
  out.push_back(
      make_array("x_faces", Shape({std::size_t(g.nx + 1)}, {"x_face"}), xf, "length", "cell boundaries along x"));
  out.push_back(
      make_array("y_faces", Shape({std::size_t(g.ny + 1)}, {"y_face"}), yf, "length", "cell boundaries along y"));
  out.push_back(make_array("slice_y", Shape({config_.slices.size()}, {"slice"}), config_.slices, "length",
                           "heights of the slices (rows averaged: see slice_rows)"));
  return out;
}

std::vector<int> Estimator::bulk_columns() const {
  const Grid& g = config_.grid;
  std::vector<int> cols;
  for (int ix = 0; ix < g.nx; ++ix) {
    const double x = g.x_centre(ix);
    if (x > g.x0 + kBulkMargin && x < g.x1 - kBulkMargin) cols.push_back(ix);
  }
  return cols;
}

std::vector<int> Estimator::slice_rows(std::size_t s) const {
  const Grid& g = config_.grid;
  const double y = config_.slices.at(s);
  const double half = 0.5 * config_.slice_width;
  std::vector<int> rows;
  if (half > 0.0) {
    for (int iy = 0; iy < g.ny; ++iy) {
      if (g.y_line(iy) < y + half && g.y_line(iy + 1) > y - half) rows.push_back(iy);
    }
  }
  if (rows.empty()) {
    int iy = static_cast<int>(std::floor((y - g.y0) / g.hy()));
    rows.push_back(std::clamp(iy, 0, g.ny - 1));
  }
  return rows;
}

// --- Observer: attached on its own ------------------------------------------------------------

std::uint32_t Estimator::wants() const {
  const std::uint32_t n = needs();
  std::uint32_t w = 0;
  if (n & (kNeedFlights | kNeedBranches | kNeedPairs)) w |= kPairEvents;
  if (n & (kNeedFlights | kNeedPoints)) w |= kWallEvents | kSieveEvents | kInjectionEvents | kRestEvents;
  if (n & kNeedSamples) w |= kSampleEvents;
  return w;
}

void Estimator::on_attach(const Scene& scene, const Sample& state) {
  if (feeder_ != nullptr && feeder_ != own_.get()) {
    throw std::logic_error(name_ + ": this estimator belongs to an EstimatorSet: attach the set, not the estimator");
  }
  if (scene_key(scene) != scene_key(scene_)) {
    throw std::invalid_argument(name_ + ": attached to a scene other than the one it was built for (" +
                                scene_key(scene) + " vs " + scene_key(scene_) + ")");
  }
  if (!own_) {
    own_ = std::make_unique<Kinematics>(scene_, config_);
    own_->add(this);
  }
  own_->attach(state);
}

void Estimator::on_pair(const PairCollision& e) {
  if (own_) own_->pair(e);
}
void Estimator::on_wall(const WallCollision& e) {
  if (own_) own_->wall(e);
}
void Estimator::on_sieve(const SieveEvent& e) {
  if (own_) own_->sieve(e);
}
void Estimator::on_injection(const Injection& e) {
  if (own_) own_->injection(e);
}
void Estimator::on_rest(const RestChange& e) {
  if (own_) own_->rest(e);
}
void Estimator::on_sample(const Sample& s) {
  if (own_) own_->sample(s);
}
void Estimator::on_run_end(double time) {
  if (own_) own_->run_end(time);
  touch();
}

}  // namespace granular::estimators
