// granular report: the paper's figures (PNG) and table (JSON, HTML) from a results file.
//
// The command checks its inputs, runs `granular fit RESULTS --json DIR/fit.json`
// (this same executable) unless --fit is given, and hands everything to the
// plotting script tools/report/report.py, run with Debian's /usr/bin/python3
// (python3-matplotlib, python3-h5py, python3-numpy). The figures, the table
// and the page are the script's; docs/reproduce.md lists them.
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "commands.hpp"
#include "progress.hpp"
#include "granular/io/results.hpp"

namespace granular::cli {

namespace fs = std::filesystem;

struct ReportOptions {
  std::string results;     // RESULTS (W = 50)
  std::string out;         // --out DIR
  std::string compare;     // --compare FILE (W = 100, Fig. 2a)
  std::string checkpoint;  // --checkpoint FILE (Fig. 1a)
  std::string summary;     // --summary FILE (run summary JSON: sieve escapes)
  std::string fit;         // --fit FILE (granular fit --json output; default: run granular fit)
  std::string reference;   // --reference FILE (the paper's values)
  double height = 0.0;     // --height Y (0: the reference's profile height)
  std::string python;      // --python EXE
  std::string script;      // --script FILE
  bool quiet = false;
  bool quick = false;  // --quick: a quick run (fit with few replicates; every figure says so)
};

namespace {

// Where the build and the install put things: the source tree (compile
// definitions) or <prefix>/share/granular next to <prefix>/bin/granular.
fs::path self_executable() {
  std::error_code ec;
  fs::path p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::path("granular") : p;
}

std::string first_existing(const std::vector<fs::path>& candidates) {
  for (const auto& c : candidates) {
    std::error_code ec;
    if (!c.empty() && fs::is_regular_file(c, ec)) return c.string();
  }
  return {};
}

std::string find_script(const ReportOptions& o) {
  if (!o.script.empty()) return o.script;
  if (const char* env = std::getenv("GRANULAR_REPORT_SCRIPT")) return env;
  const fs::path share = self_executable().parent_path().parent_path() / "share" / "granular";
  std::vector<fs::path> c{share / "report.py"};
#ifdef GRANULAR_REPORT_SCRIPT
  c.emplace_back(GRANULAR_REPORT_SCRIPT);
#endif
  const std::string s = first_existing(c);
  if (s.empty()) {
    throw std::runtime_error("cannot find report.py (looked in " + share.string() +
                             "; pass --script FILE or set GRANULAR_REPORT_SCRIPT)");
  }
  return s;
}

std::string find_reference(const ReportOptions& o) {
  if (!o.reference.empty()) return o.reference;
  const fs::path share = self_executable().parent_path().parent_path() / "share" / "granular";
  std::vector<fs::path> c{share / "denniston-li-1999.toml"};
#ifdef GRANULAR_DATA_DIR
  c.emplace_back(fs::path(GRANULAR_DATA_DIR) / "reference" / "denniston-li-1999.toml");
#endif
  const std::string s = first_existing(c);
  if (s.empty()) {
    throw std::runtime_error("cannot find denniston-li-1999.toml (looked in " + share.string() +
                             "; pass --reference FILE)");
  }
  return s;
}

// The file exists, is readable and starts with the HDF5 signature; the
// script checks that it is a results file (and names what is wrong).
void check_hdf5(const std::string& path, const std::string& what) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw std::runtime_error(path + ": no such file (" + what + ")");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot read (" + what + ")");
  char sig[8] = {};
  in.read(sig, 8);
  static const char kSig[8] = {'\x89', 'H', 'D', 'F', '\r', '\n', '\x1a', '\n'};
  if (in.gcount() != 8 || !std::equal(sig, sig + 8, kSig)) {
    throw std::runtime_error(path + ": not an HDF5 file (" + what + ")");
  }
}

std::string last_line(const std::string& path) {
  std::ifstream in(path);
  std::string line, last;
  while (std::getline(in, line)) {
    if (!line.empty()) last = line;
  }
  return last;
}

}  // namespace

CLI::App* add_report_command(CLI::App& app, std::shared_ptr<ReportOptions>& options) {
  options = std::make_shared<ReportOptions>();
  auto& o = *options;
  auto* cmd = app.add_subcommand(
      "report",
      "The paper's figures (PNG) and a table of compared numbers (table.json, index.html) from a results file.\n"
      "Runs `granular fit` on RESULTS (unless --fit) and the plotting script report.py with /usr/bin/python3\n"
      "(Debian's python3-matplotlib). See docs/reproduce.md.");
  cmd->add_option("RESULTS", o.results, "Results file (granular run --estimators ... --out) of the W = 50 chute")
      ->required();
  cmd->add_option("-o,--out", o.out, "Output directory (created): *.png, table.json, figures.json, index.html")
      ->required();
  cmd->add_option("--compare", o.compare, "Second results file (W = 100) overlaid in Fig. 2a");
  cmd->add_option("--checkpoint", o.checkpoint, "Checkpoint (granular run --checkpoint) drawn in Fig. 1a");
  cmd->add_option("--summary", o.summary, "Run summary JSON (granular run --summary): passes through the system");
  cmd->add_option("--fit", o.fit, "Fit JSON (granular fit --json) to use instead of running granular fit");
  cmd->add_option("--reference", o.reference, "The paper's values (default: data/reference/denniston-li-1999.toml)");
  cmd->add_option("--height", o.height, "Height y of the profiles (default: the reference's, 100)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--python", o.python, "Python interpreter with matplotlib, h5py, numpy (default /usr/bin/python3)");
  cmd->add_option("--script", o.script, "The plotting script (default: the installed or source-tree report.py)");
  cmd->add_flag("-q,--quiet", o.quiet, "No progress lines");
  cmd->add_flag("--quick", o.quick,
                "RESULTS come from a quick run: granular fit with --quick, and every figure notes it");
  return cmd;
}

int report_command(const ReportOptions& o) {
  check_hdf5(o.results, "the results file");
  // The results file's format and version checked before anything uses it
  // (granular::io); its contents are checked by granular fit, run below, and
  // by report.py as it reads them.
  (void)io::probe_results(o.results);
  if (!o.compare.empty()) check_hdf5(o.compare, "--compare");
  if (!o.checkpoint.empty()) check_hdf5(o.checkpoint, "--checkpoint");
  for (const auto* f : {&o.summary, &o.fit, &o.reference}) {
    std::error_code ec;
    if (!f->empty() && !fs::is_regular_file(*f, ec)) throw std::runtime_error(*f + ": no such file");
  }
  const std::string script = find_script(o);
  const std::string reference = find_reference(o);
  std::string python = o.python;
  if (python.empty()) python = std::getenv("GRANULAR_PYTHON") ? std::getenv("GRANULAR_PYTHON") : "/usr/bin/python3";
  if (access(python.c_str(), X_OK) != 0) {
    throw std::runtime_error(python + ": no such interpreter (install Debian's python3-matplotlib, or pass --python)");
  }
  std::error_code ec;
  fs::create_directories(o.out, ec);
  if (ec) throw std::runtime_error(o.out + ": cannot create the output directory (" + ec.message() + ")");

  // The fit: the same numbers for the figure's line and the table.
  std::string fit = o.fit, fit_error;
  Progress progress("granular report", o.quiet);
  const int steps = fit.empty() ? 2 : 1;
  if (fit.empty()) {
    const std::string json = (fs::path(o.out) / "fit.json").string();
    const std::string log = (fs::path(o.out) / "fit.log").string();
    fs::remove(json, ec);
    std::vector<std::string> fit_args{self_executable().string(), "fit", o.results, "--json", json};
    if (o.quick) fit_args.emplace_back("--quick");
    for (const std::string& a : progress_arguments()) fit_args.push_back(a);
    // Said in the progress lines while it runs, and once it is done (a failed
    // fit is reported with the script's outcome below).
    progress.start("step 1 of 2, granular fit on " + o.results +
                   ", run by the report because no --fit was given (log " + log + ")");
    const double fit0 = wall_seconds();
    const int rc = spawn_process(fit_args, log);
    progress.clear();
    if (rc == 0 && fs::exists(json)) {
      fit = json;
      if (!o.quiet) {
        std::fprintf(stderr,
                     "granular report: ran granular fit on %s itself (no --fit given): %s, log %s. To reuse a fit: "
                     "granular fit %s --json FIT.json, then granular report ... --fit FIT.json\n",
                     o.results.c_str(), clock_time(wall_seconds() - fit0).c_str(), log.c_str(), o.results.c_str());
      }
    } else {
      fit_error = "granular fit exit " + std::to_string(rc) + ": " + last_line(log);
    }
  }

  std::vector<std::string> args{python, script, "--results", o.results, "--out", o.out, "--reference", reference};
  auto add = [&](const char* flag, const std::string& v) {
    if (!v.empty()) {
      args.emplace_back(flag);
      args.push_back(v);
    }
  };
  add("--compare", o.compare);
  add("--checkpoint", o.checkpoint);
  add("--summary", o.summary);
  add("--fit", fit);
  add("--fit-error", fit_error);
  if (o.height > 0) add("--height", format("%.17g", o.height));
  if (o.quick) args.emplace_back("--quick");
  progress.start(format("step %d of %d, the figures (%s)", steps, steps, script.c_str()));
  const int rc = spawn_process(args);
  progress.clear();
  if (rc == 127) throw std::runtime_error("cannot run " + python + " " + script);
  // The script printed its own one-line error ("granular report: FILE: what").
  if (rc != 0) return kExitFailure;
  if (!fit_error.empty() && !o.quiet) {
    std::cerr << "granular report: note: " << fit_error << " (the table says which numbers the report fitted itself)\n";
  }
  return kExitOk;
}

}  // namespace granular::cli
