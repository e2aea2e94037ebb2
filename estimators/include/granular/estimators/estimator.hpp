// granular estimators — the framework every estimator is built on.
//
// An Estimator is an Observer (attach it to an Engine, or replay a recorded
// stream into it) with
//   - a configuration: the grid (region, cells), the time windows, the slice
//     heights, and its own keys; validated with messages naming the key;
//   - accumulation from events into raw sums per window (sums.hpp), through
//     the kinematics layer (kinematics.hpp);
//   - merge(other): adds other's sums window by window. The result equals
//     having fed one instance both inputs (two halves of a run, or replicas of
//     one scene). Merging checks that the scene's physics, the grid, the
//     windows and every option agree, and throws MergeError otherwise;
//   - reset(): forget everything, keep observing from now;
//   - results(): computed lazily from the sums, with error bars: every result
//     marked statistical gets <name>_err (standard error from block averaging
//     the per-window jackknife influence series, blocking.hpp), <name>_tau
//     (integrated autocorrelation time [time]) and <name>_converged (1, or 0
//     when the run is too short for its correlation time);
//   - state() / load_state(): the raw sums as named arrays (granular::io,
//     granular/io/results.hpp, writes and reads them; load_state checks each
//     stored array against this estimator's own layout).
//
// Estimators register themselves by name (GRANULAR_REGISTER_ESTIMATOR in
// their .cpp), so tools select them with --estimators stress,profiles,... and
// adding one edits no central list.
//
// Attaching many estimators through one EstimatorSet shares the per-grain
// flight tracking between those on the same grid: that is what the tools do.
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "granular/estimators/grid.hpp"
#include "granular/estimators/kinematics.hpp"
#include "granular/estimators/named_array.hpp"
#include "granular/estimators/sums.hpp"
#include "granular/observer.hpp"
#include "granular/scene.hpp"

namespace granular::estimators {

// merge() of estimators that cannot be combined; what() says what differs.
class MergeError : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

class Kinematics;  // the per-grid grain tracker (private)

class Estimator : public Observer {
 public:
  // `options`: every option (common and own) as text with its declared type,
  // from the estimator's OptionKeys (OptionKeys::list of its settled config).
  Estimator(std::string name, const Scene& scene, CommonConfig config, Layout layout, OptionList options);
  // An estimator with the common keys only; `config` is settled (the grid
  // left unset takes the scene's, every common rule is checked: ConfigError).
  Estimator(std::string name, const Scene& scene, CommonConfig config, Layout layout);
  ~Estimator() override;
  Estimator(const Estimator&) = delete;
  Estimator& operator=(const Estimator&) = delete;

  // --- identity and configuration --------------------------------------------
  const std::string& name() const { return name_; }
  const Scene& scene() const { return scene_; }
  const CommonConfig& config() const { return config_; }
  const Grid& grid() const { return config_.grid; }
  const Layout& layout() const { return layout_; }
  // [bytes] the per-window sums of one time window (docs/reliability.md bounds
  // the window count by kWindowSumsBudget).
  std::size_t window_bytes() const { return shape_.size() * sizeof(double); }
  // Every option (common and own) as text: make_estimator(name(), scene(),
  // options()) builds an identical, empty estimator. Given at construction
  // (the config is fixed from then on), so no key can be left out.
  const Options& options() const { return options_.values; }
  // Each option's declared type (what results files store it as).
  const std::map<std::string, OptionType>& option_types() const { return options_.types; }

  // --- accumulation (called by the kinematics layer) -------------------------
  virtual std::uint32_t needs() const = 0;  // Need flags
  virtual void on_flight(const Flight& /*f*/, Sums& /*out*/) {}
  virtual void on_branch(const Branch& /*b*/, Sums& /*out*/) {}
  virtual void on_point(const PointEvent& /*p*/, Sums& /*out*/) {}
  // A scheduled sample of every grain (needs() & kNeedSamples); `window` is
  // the window of s.time. Samples arrive only if the engine schedules them:
  // sample_interval() says how often this estimator wants them.
  virtual void on_state_sample(const Sample& /*s*/, std::int64_t /*window*/, Sums& /*out*/) {}
  // [time] the sample interval this estimator needs (0: it uses no samples).
  // Tools schedule samples at the smallest interval any estimator asks for
  // unless the user chose one.
  virtual double sample_interval() const { return 0.0; }
  // A hint given before an EstimatorSet delivers the pair collision of grains
  // i and j (to every member, before any member's work on it): an estimator
  // keeping a record per grain may start loading those records so that the
  // cache misses overlap the other members' work. Changes no result.
  virtual void prefetch(std::uint32_t /*i*/, std::uint32_t /*j*/) const {}

  // --- state beyond the per-window sums ----------------------------------------
  // Estimators that keep more than Sums (raw values with a size cap, per-grain
  // tags) expose it here. extra_state() is appended to state() (names must not
  // clash with the layout's fields), load_extra_state() receives every array
  // of a stored state, merge_extra() is called by merge() after the checks
  // and the sums (other is the same estimator type with equal options), and
  // reset_extra() by reset().
  virtual std::vector<NamedArray> extra_state() const { return {}; }
  virtual void load_extra_state(const std::vector<NamedArray>& /*arrays*/) {}
  virtual void merge_extra(const Estimator& /*other*/) {}
  virtual void reset_extra() {}
  // The current time of the feeding kinematics layer (NaN when not attached):
  // for extra_state() to close flights still open.
  double now() const;

  // --- the framework -----------------------------------------------------------
  void merge(const Estimator& other);  // throws MergeError
  void reset();
  // Committed sums plus the flights in progress and the observed time up to
  // now (the estimator's own sums are not changed).
  Sums snapshot() const;
  std::vector<NamedArray> state() const;
  void load_state(const std::vector<NamedArray>& arrays);  // replaces the sums; throws std::invalid_argument
  // Results with error bars (cached until the sums change).
  const std::vector<NamedArray>& results() const;
  // Results without error bars (one evaluation; cheap).
  std::vector<NamedArray> values() const;
  double observed_time() const;  // [time] total observed time (snapshot)

  // --- Observer: attaching the estimator on its own ----------------------------
  std::uint32_t wants() const final;
  void on_attach(const Scene& scene, const Sample& state) final;
  void on_pair(const PairCollision& e) final;
  void on_wall(const WallCollision& e) final;
  void on_sieve(const SieveEvent& e) final;
  void on_injection(const Injection& e) final;
  void on_rest(const RestChange& e) final;
  void on_sample(const Sample& s) final;
  void on_run_end(double time) final;

 protected:
  // The results from the sums of all windows (or all windows but one, for the
  // error bars): arrays marked statistical get error bars. Must be a pure
  // function of `totals`.
  virtual std::vector<NamedArray> evaluate(const Totals& totals) const = 0;

  // For estimators with extra state: the time this estimator observes from
  // (its attach or latest reset; NaN before), and its own sums (merge_extra()
  // may add to them, e.g. flights completed by joining two halves of a run).
  double observing_since() const { return since_; }
  Sums& own_sums() {
    touch();
    return sums_;
  }

  // Helpers for evaluate(): grid coordinates as arrays.
  std::vector<NamedArray> grid_arrays() const;
  // Rows whose cells overlap slice s (CommonConfig::slices).
  std::vector<int> slice_rows(std::size_t s) const;
  // The "bulk" across a chute: columns whose cell centres lie more than
  // kBulkMargin (2.5 mean diameters) inside the grid's left and right edges.
  // Slice results averaged over them (slice_bulk_*) get their own error bars.
  static constexpr double kBulkMargin = 5.0;  // [length]
  std::vector<int> bulk_columns() const;

 private:
  friend class Kinematics;
  friend class EstimatorSet;
  std::string name_;
  Scene scene_;
  CommonConfig config_;
  OptionList options_;
  Layout layout_;
  BlockShape shape_;
  Sums sums_;
  double since_ = std::numeric_limits<double>::quiet_NaN();  // open observation segment start
  Kinematics* feeder_ = nullptr;                             // the tracker that feeds this estimator
  std::unique_ptr<Kinematics> own_;                          // when attached on its own
  mutable std::vector<NamedArray> results_;
  mutable bool results_valid_ = false;
  void touch() { results_valid_ = false; }
};

// --- the registry ------------------------------------------------------------------

using Factory = std::unique_ptr<Estimator> (*)(const Scene& scene, const Options& options);

struct RegistryEntry {
  std::string name;
  std::string description;  // one line
  Factory make = nullptr;
};

// Adds an estimator to the table (called by GRANULAR_REGISTER_ESTIMATOR).
bool register_estimator(std::string name, std::string description, Factory make);
// Every registered estimator, sorted by name.
std::vector<RegistryEntry> registered_estimators();
// Builds `name` for `scene` with `options` (options_for(name, ...) applied
// first: keys prefixed with other estimators' names are ignored). Throws
// ConfigError for an unknown name or a bad option.
std::unique_ptr<Estimator> make_estimator(std::string_view name, const Scene& scene, const Options& options = {});
// Splits "a,b,c" and checks every name (ConfigError lists the known ones).
std::vector<std::string> parse_estimator_list(std::string_view list);

#define GRANULAR_ESTIMATOR_CONCAT2(a, b) a##b
#define GRANULAR_ESTIMATOR_CONCAT(a, b) GRANULAR_ESTIMATOR_CONCAT2(a, b)
// In an estimator's .cpp: GRANULAR_REGISTER_ESTIMATOR(Stress, "stress", "one line").
// The class needs a constructor Class(const Scene&, const Options&).
#define GRANULAR_REGISTER_ESTIMATOR(Class, name, description)                                                     \
  namespace {                                                                                                     \
  const bool GRANULAR_ESTIMATOR_CONCAT(granular_registered_, Class) = ::granular::estimators::register_estimator( \
      name, description,                                                                                          \
      [](const ::granular::Scene& s, const ::granular::estimators::Options& o)                                    \
          -> std::unique_ptr<::granular::estimators::Estimator> { return std::make_unique<Class>(s, o); });       \
  }

// --- many estimators as one observer ------------------------------------------------

// Owns estimators and feeds them as one observer; estimators on the same grid
// and windows share one kinematics layer (the per-grain flight tracking and
// the cell walks are done once for all of them).
class EstimatorSet : public Observer {
 public:
  EstimatorSet();
  ~EstimatorSet() override;
  EstimatorSet(const EstimatorSet&) = delete;
  EstimatorSet& operator=(const EstimatorSet&) = delete;

  // Adds an estimator (before the set is attached). Returns it.
  Estimator& add(std::unique_ptr<Estimator> estimator);
  std::size_t size() const { return members_.size(); }
  Estimator& operator[](std::size_t i) { return *members_[i]; }
  const Estimator& operator[](std::size_t i) const { return *members_[i]; }
  Estimator* find(std::string_view name);  // nullptr if absent

  std::uint32_t wants() const override;
  void on_attach(const Scene& scene, const Sample& state) override;
  void on_pair(const PairCollision& e) override;
  void on_wall(const WallCollision& e) override;
  void on_sieve(const SieveEvent& e) override;
  void on_injection(const Injection& e) override;
  void on_rest(const RestChange& e) override;
  void on_sample(const Sample& s) override;
  void on_run_end(double time) override;
  // The smallest sample_interval() > 0 of the members (0: none needs samples).
  double sample_interval() const;

 private:
  std::vector<std::unique_ptr<Estimator>> members_;
  std::vector<std::unique_ptr<Kinematics>> kinematics_;
  bool attached_ = false;
};

}  // namespace granular::estimators
