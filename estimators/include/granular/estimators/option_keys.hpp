// granular estimators — one declaration per option key.
//
// An estimator's options are a typed config (a plain struct with defaults);
// the text form (`--set KEY=VALUE`, a results file's /options) exists only at
// the boundary. Each key is declared once, as an OptionKey: its name, how
// its text is read into the config (with the key's own rule and the message
// convention "estimator: key = value: rule"), and how the config writes it
// back. From that one list come
//   - parsing (OptionKeys::read, keys in declaration order),
//   - the options() that merges compare and results files store
//     (OptionKeys::write: every declared key, so none can be lost),
//   - the refusal of unknown keys, listing the known ones (OptionKeys::names).
// Rules that involve several keys or the scene are the config's validate().
// The common keys (region, cells, window, t0, slices, slice_width) are one
// such list, common_keys() (grid.hpp's parse_common and to_options use it).
#pragma once

#include <functional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "granular/estimators/grid.hpp"
#include "granular/scene.hpp"

namespace granular::estimators {

template <typename Config>
struct OptionKey {
  std::string key;
  // Reads `key` from `options` into `config` and removes it; when absent,
  // leaves the default (a key whose default depends on the scene or on keys
  // read before it sets it here). Throws ConfigError.
  std::function<void(std::string_view estimator, const std::string& key, const Scene& scene, Options& options,
                     Config& config)>
      read;
  // The value that reads back to exactly `config`'s (%.17g numbers).
  std::function<std::string(const Config& config)> write;
};

template <typename Config>
class OptionKeys {
 public:
  explicit OptionKeys(std::vector<OptionKey<Config>> keys) : keys_(std::move(keys)) {}

  void read(std::string_view estimator, const Scene& scene, Options& options, Config& config) const {
    for (const OptionKey<Config>& k : keys_) k.read(estimator, k.key, scene, options, config);
  }
  // Adds every key's value to `out`.
  void write(const Config& config, Options& out) const {
    for (const OptionKey<Config>& k : keys_) out[k.key] = k.write(config);
  }
  std::vector<std::string> names() const {
    std::vector<std::string> n;
    for (const OptionKey<Config>& k : keys_) n.push_back(k.key);
    return n;
  }

 private:
  std::vector<OptionKey<Config>> keys_;
};

// The keys every estimator takes, in the order they are read.
const OptionKeys<CommonConfig>& common_keys();

// --- keys of the common shapes -------------------------------------------------

// A number; `ok` is the key's rule, `rule` its text ("must be > 0 (length)").
template <typename Config>
OptionKey<Config> number_key(std::string key, double Config::*field, bool (*ok)(double), std::string rule) {
  return {std::move(key),
          [field, ok, rule](std::string_view est, const std::string& k, const Scene&, Options& o, Config& c) {
            auto it = o.find(k);
            if (it == o.end()) return;
            c.*field = parse_number(est, k, it->second);
            if (!ok(c.*field)) refuse_option(est, k, it->second, rule);
            o.erase(it);
          },
          [field](const Config& c) { return format_number(c.*field); }};
}

// A point "x,y" inside the scene's domain (parse_point: the default is
// checked too).
template <typename Config>
OptionKey<Config> point_key(std::string key, double Config::*x, double Config::*y) {
  return {std::move(key),
          [x, y](std::string_view est, const std::string& k, const Scene& scene, Options& o, Config& c) {
            parse_point(est, scene, o, k, c.*x, c.*y);
          },
          [x, y](const Config& c) { return format_number(c.*x) + "," + format_number(c.*y); }};
}

inline bool positive(double v) { return v > 0.0; }
inline bool non_negative(double v) { return v >= 0.0; }

}  // namespace granular::estimators
