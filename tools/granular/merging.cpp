// granular command — merging results files exactly, and the spread between
// replicas (merging.hpp).
#include "merging.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <set>

#include "commands.hpp"

namespace granular::cli {

namespace es = granular::estimators;

namespace {

std::string get(const std::map<std::string, std::string>& m, const std::string& key) {
  const auto it = m.find(key);
  return it == m.end() ? std::string() : it->second;
}

// Sum of the inputs' /run value `key` read as numbers; "" when any lacks it.
std::string sum_of(const std::vector<io::ResultsFile>& files, const std::string& key, bool integer) {
  long double sum = 0;
  std::uint64_t isum = 0;
  for (const io::ResultsFile& f : files) {
    const std::string v = get(f.run, key);
    if (v.empty()) return "";
    char* end = nullptr;
    if (integer) {
      const unsigned long long x = std::strtoull(v.c_str(), &end, 10);
      if (end == v.c_str() || *end != '\0') return "";
      isum += x;
    } else {
      const double x = std::strtod(v.c_str(), &end);
      if (end == v.c_str() || *end != '\0') return "";
      sum += x;
    }
  }
  return integer ? std::to_string(isum) : es::format_number(static_cast<double>(sum));
}

}  // namespace

Merged merge_results_files(const std::vector<std::string>& paths, const std::string& tool,
                           const std::function<void(std::size_t)>& progress) {
  if (paths.empty()) throw UsageError("give the results files to merge");
  std::vector<io::ResultsFile> files;
  for (const std::string& path : paths) {
    files.push_back(io::read_results(path));
    if (progress) progress(files.size() / 2);  // reading: the first half of the work
  }
  std::vector<std::map<std::string, std::string>> runs;
  for (const io::ResultsFile& f : files) runs.push_back(f.run);
  io::ResultsFile& base = files.front();
  for (std::size_t f = 1; f < files.size(); ++f) {
    const io::ResultsFile& other = files[f];
    if (es::scene_key(other.scene) != es::scene_key(base.scene)) {
      throw UsageError(other.path + " is a run of another scene than " + base.path +
                       " (only replicas of one scene, seeds aside, merge)");
    }
    if (other.estimators.size() != base.estimators.size()) {
      throw UsageError(other.path + " holds " + std::to_string(other.estimators.size()) + " estimators, " + base.path +
                       " " + std::to_string(base.estimators.size()));
    }
    for (const auto& mine : base.estimators) {
      const es::Estimator* match = nullptr;
      for (const auto& theirs : other.estimators) {
        if (theirs->name() == mine->name()) match = theirs.get();
      }
      if (match == nullptr)
        throw UsageError(other.path + " has no estimator " + mine->name() + " (" + base.path + " has)");
      try {
        mine->merge(*match);
      } catch (const es::MergeError& e) {
        throw UsageError(other.path + ": " + e.what());
      }
    }
    if (progress) progress(files.size() / 2 + (f + 1) / 2);
  }
  Merged out;
  std::map<std::string, std::string>& run = out.run;
  if (files.size() == 1) {
    // The same run, its results recomputed: what it recorded stays true.
    run = runs.front();
    run["merged_from"] = paths.front();
  } else {
    std::string from, seeds, sets;
    std::set<std::string> reasons;
    for (std::size_t f = 0; f < files.size(); ++f) {
      from += (f ? "," : "") + paths[f];
      seeds += (f ? "," : "") + get(runs[f], "seed");
      sets += (f ? ";" : "") + get(runs[f], "scene_set");
      reasons.insert(get(runs[f], "stop_reason"));
    }
    run["merged_from"] = from;
    run["seeds"] = seeds;
    run["scene_sets"] = sets;
    for (const char* key : {"collisions", "transient_collisions", "events"}) {
      const std::string s = sum_of(files, key, true);
      if (!s.empty()) run[key] = s;
    }
    for (const char* key : {"simulated_time", "cpu_seconds"}) {
      const std::string s = sum_of(files, key, false);
      if (!s.empty()) run[key] = s;
    }
    if (reasons.size() == 1) {
      run["stop_reason"] = *reasons.begin();
    } else {
      std::string mixed = "mixed:";
      for (const std::string& r : reasons) mixed += (mixed.size() > 6 ? "," : " ") + r;
      run["stop_reason"] = mixed;
    }
    for (const char* key : {"scene", "estimators"}) {
      const std::string v = get(runs.front(), key);
      if (!v.empty()) run[key] = v;
    }
  }
  run["inputs"] = std::to_string(files.size());
  run["tool"] = tool;
  out.base = std::move(files.front());
  return out;
}

namespace {

// The results of the estimator `name` in every replica that has it.
std::vector<const std::vector<es::NamedArray>*> results_named(const std::vector<io::ResultsFile>& replicas,
                                                              const std::string& name) {
  std::vector<const std::vector<es::NamedArray>*> rres;
  for (const io::ResultsFile& r : replicas) {
    for (const auto& e : r.estimators) {
      if (e->name() == name) rres.push_back(&e->results());
    }
  }
  return rres;
}

// Whether every replica's results hold a float array named as `x`, of its size.
bool in_every_replica(const std::vector<const std::vector<es::NamedArray>*>& rres, const es::NamedArray& x) {
  bool same_shape = true;
  for (const auto* rr : rres) {
    const es::NamedArray* xr = es::find_array_or_null(*rr, x.name);
    same_shape = same_shape && xr != nullptr && !xr->integer && xr->size() == x.size();
  }
  return same_shape;
}

}  // namespace

Spread replica_spread(const std::vector<io::ResultsFile>& replicas, const io::ResultsFile& merged) {
  Spread s;
  const std::size_t R = replicas.size();
  if (R < 2) return s;
  for (const auto& m : merged.estimators) {
    const std::vector<es::NamedArray>& mres = m->results();
    const std::vector<const std::vector<es::NamedArray>*> rres = results_named(replicas, m->name());
    if (rres.size() != R) continue;
    std::vector<es::NamedArray>& out = s.arrays[m->name()];
    for (const es::NamedArray& x : mres) {
      if (x.integer) continue;
      const es::NamedArray* err = es::find_array_or_null(mres, x.name + "_err");
      if (err == nullptr || err->size() != x.size()) continue;
      if (!in_every_replica(rres, x)) continue;
      es::NamedArray mean, rerr;
      mean.name = x.name + "_replica_mean";
      mean.shape = x.shape;
      mean.unit = x.unit;
      mean.description = "mean of the replicas' " + x.name;
      rerr.name = x.name + "_replica_err";
      rerr.shape = x.shape;
      rerr.unit = x.unit;
      rerr.description = "standard error of the replicas' mean of " + x.name + " (sd over replicas / sqrt(R))";
      mean.f64.resize(x.size());
      rerr.f64.resize(x.size());
      std::vector<double> ratios;
      for (std::size_t k = 0; k < x.size(); ++k) {
        double sum = 0;
        for (const auto* rr : rres) sum += es::find_array(*rr, x.name).f64[k];
        const double mu = sum / static_cast<double>(R);
        double ss = 0;
        for (const auto* rr : rres) {
          const double d = es::find_array(*rr, x.name).f64[k] - mu;
          ss += d * d;
        }
        mean.f64[k] = mu;
        rerr.f64[k] = std::sqrt(ss / static_cast<double>(R - 1)) / std::sqrt(static_cast<double>(R));
        const double e = err->f64[k];
        if (std::isfinite(rerr.f64[k]) && std::isfinite(e) && e > 0) ratios.push_back(rerr.f64[k] / e);
      }
      const std::string key = m->name() + "/" + x.name;
      s.elements[key] = ratios.size();
      if (!ratios.empty()) {
        std::nth_element(ratios.begin(), ratios.begin() + static_cast<std::ptrdiff_t>(ratios.size() / 2), ratios.end());
        s.median_ratio[key] = ratios[ratios.size() / 2];
      }
      out.push_back(std::move(mean));
      out.push_back(std::move(rerr));
    }
  }
  return s;
}

}  // namespace granular::cli
