// granular fit: the command's shared parts, private to tools/granular. The
// command (FitCommand) runs in steps: the options, loading the results file
// and the fits (cmd_fit.cpp), then the output: the table and the JSON
// (fit_output.cpp). The members are what one step hands to the next.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <vector>

#include "commands.hpp"
#include "progress.hpp"
#include "granular/estimators/named_array.hpp"
#include "granular/fit/conductivity.hpp"
#include "granular/fit/powerlaw.hpp"
#include "granular/fit/survival_model.hpp"

namespace granular::cli {

struct FitOptions {
  std::string file;               // FILE (results, HDF5)
  std::string json;               // --json FILE
  std::string bootstrap = "200";  // --bootstrap N (0 or >= 2)
  std::string gof = "100";        // --gof N (0 = skip, else >= 2)
  std::uint64_t seed = 1999;      // --seed S
  double level = 0.9;             // --level L
  std::string xmin_range;         // --xmin-range LO,HI (free time)
  std::string path_xmin_range;    // --path-xmin-range LO,HI (free path)
  std::string kappa_window;       // --kappa-window LO,HI (x across the chute)
  double slice = 0.0;             // --slice Y (used when given)
  bool quick = false;             // --quick
  unsigned threads = 0;           // --threads N (0 = all cores)
  CLI::App* command = nullptr;
};

namespace fit_detail {

namespace gf = granular::fit;
namespace ge = granular::estimators;
using nlohmann::json;

inline constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
inline constexpr double kInf = std::numeric_limits<double>::infinity();

// A number in 6 significant digits, "inf" or "-" (NaN).
std::string g6(double v);

// --- the results file -------------------------------------------------------------

struct FileContents {
  bool free_times = false, energy = false;
};

// --- the power-law tails -------------------------------------------------------------

struct TailData {
  std::string key;     // "free_time", "free_path" (JSON)
  std::string label;   // "free time"
  std::string symbol;  // "tau", "l"
  std::string unit;    // of the values
  std::string prefix;  // top-level JSON prefix: "alpha", "path_alpha"
  std::string source;  // "raw" or "binned"
  std::string note;    // why binned / what was dropped
  // raw
  std::vector<double> values;
  std::vector<std::uint8_t> censored;
  std::vector<std::uint64_t> groups;
  std::size_t dropped_invalid = 0;  // non-finite or <= 0 values left out
  // binned
  std::vector<double> edges, counts;
  bool available = false;
  std::string missing;  // when !available: what is missing
};

struct TailFit {
  const TailData* data = nullptr;
  bool done = false;
  gf::PowerLawFit ml;
  gf::BinnedPowerLawFit binned;
  bool gof_done = false;
  gf::GofResult gof;
  bool cmp_done = false;
  gf::PowerLawComparison cmp;
  std::string gof_note, cmp_note;
  double seconds = 0.0;  // wall seconds: all of this fit
  double seconds_fit = 0.0, seconds_gof = 0.0, seconds_compare = 0.0;
  // unified view
  // alpha() is the density exponent (the paper's alpha); alpha_survival() = alpha() - 1.
  const gf::Estimate& alpha() const { return data->source == "raw" ? ml.alpha_density : binned.alpha_density; }
  const gf::Estimate& alpha_survival() const {
    return data->source == "raw" ? ml.alpha_survival : binned.alpha_survival;
  }
  const gf::Estimate& x_min() const { return data->source == "raw" ? ml.x_min : binned.x_min; }
  bool converged() const { return data->source == "raw" ? ml.converged : binned.converged; }
  const std::string& message() const { return data->source == "raw" ? ml.message : binned.message; }
  std::string method() const {
    if (data->source == "raw") {
      std::string m = "maximum likelihood on raw values (continuous power law above x_min";
      m += data->censored.empty() ? "" : ", right-censoring";
      m += "), x_min by Kolmogorov-Smirnov";
      return m;
    }
    return "binned multinomial likelihood on the histogram (Virkar & Clauset 2014), x_min = the edge by KS; "
           "no censoring, no groups";
  }
};

// --- whether a reported number's error can be used ------------------------------------
//
// A quantity is `converged` when its fit converged AND its error and interval
// are finite AND they rest on enough data: at least kMinTail uncensored values
// in a power-law tail, bootstrap replicates enough for a percentile interval
// (at least 5 beyond each end: 10 / (1 - level) successful, at most 10%
// failed), bootstrap groups (grains) at least kMinGroups, and, for the
// conductivity, input errors (Q_x, dT/dx, rho nu) whose block averaging
// converged in every fitted cell (the energy estimator's *_converged arrays).
// docs/cli.md "granular fit", "Converged flags", lists the rule of each key.
struct Verdict {
  bool converged = false;
  std::string why;  // when !converged: what is missing, one phrase
};

inline constexpr std::size_t kMinTail = 50;    // uncensored values in a tail (the x_min scan's own minimum)
inline constexpr std::size_t kMinGroups = 20;  // grains for a bootstrap over grains
inline constexpr std::size_t kMinCells = 3;    // cells of a proportional fit (ndf >= 2)

// Successful replicates a percentile interval at `level` needs: 5 beyond each end.
std::size_t min_replicates(double level);

// The command in its steps, in order: options, load, the fits, the verdicts,
// the table, the JSON. The members are what one step hands to the next.
class FitCommand {
 public:
  explicit FitCommand(const FitOptions& options) : o(options), file(options.file) {}

  int run();

 private:
  // The replicate counts, the level and the ranges, checked.
  void read_options();
  // The free-times arrays of the file (raw values, else histograms).
  void load();
  // The free-time and free-path power laws.
  void fit_tails();
  // The paper's model for the free times.
  void fit_paper_model();
  // The conductivity from the energy estimator's slices.
  void fit_conductivity();
  // One slice's cells, and the two proportional fits through them.
  void fit_slices(const std::vector<ge::NamedArray>& er);
  // The units of kappa (Q_x over dT/dx) and of kappa / (rho f_c): named when
  // the inputs have the energy estimator's units, else written as quotients.
  void set_units(const std::string& q, const std::string& g, const std::string& r);
  // The convergence of every reported quantity.
  void judge();
  void print_table();
  json paper_model_json() const;
  json conductivity_json() const;
  // The top-level keys of one power-law tail (prefix p: "alpha", "path_alpha").
  static void top_tail(json& j, const TailFit& t, const std::string& p);
  // <key>_converged for every reported key, and why each family is not.
  void add_convergence(json& j) const;
  void write_json() const;

  const FitOptions& o;
  const std::string& file;
  const double wall0 = wall_seconds(), cpu0 = cpu_seconds();
  // One line per interval in a log (progress.hpp): the steps, in order.
  Progress progress{"granular fit", false};
  // the options
  bool slice_given = false;
  std::size_t boot = 0, gof = 0;
  std::pair<double, double> xr{0.0, kInf}, pr{0.0, kInf}, kw{-kInf, kInf};
  // the file
  FileContents contents;
  std::vector<std::string> missing;  // "free-times: not in FILE", ...
  TailData tau, path;
  std::vector<ge::NamedArray> ft_results;
  double dropped_flights = kNaN, kept_flights = kNaN;
  bool raw_sampled = false;
  // the fits
  TailFit tau_fit, path_fit;
  bool sm_done = false;
  gf::SurvivalModelFit sm;
  std::string sm_source, sm_note;
  double sm_seconds = 0;
  bool kappa_done = false;
  gf::ConductivityFit cond;
  std::string energy_missing;
  double slice_y = kNaN;
  std::size_t slice_index = 0, cells_dropped = 0, cells_no_rho = 0;
  std::string q_unit, g_unit, r_unit, kappa_unit = "(Q unit)/(dT/dx unit)", ratio_unit = "";
  std::vector<bool> cell_inputs_converged, cell_rho_converged;  // per fitted cell, input order
  std::string inputs_unknown;                                   // *_converged arrays the file lacks
  // the verdicts
  Verdict v_alpha, v_path, v_alpha_xmin, v_path_xmin, v_alpha_p, v_path_p, v_sm, v_kappa, v_ratio;
  std::vector<std::pair<std::string, const Verdict*>> verdicts;  // every reported quantity's, in table order
  std::size_t converged_fits = 0, attempted = 0;
};

}  // namespace fit_detail
}  // namespace granular::cli
