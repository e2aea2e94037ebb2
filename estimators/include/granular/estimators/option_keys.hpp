// granular estimators — one declaration per option key.
//
// An estimator's options are a typed config: a plain struct with defaults,
// derived from CommonConfig (configs.hpp holds the built-in ones). The text
// form (`--set KEY=VALUE`, a results file's /options) exists only at the
// boundary. Each key is declared once, as an OptionKey: its name, its type
// (OptionType: how its text is parsed, and the HDF5 type results files store
// it with), how its text is read into the config, its rule (which may also
// fill a default that depends on the scene or on keys before it), and how the
// config writes it back. From that one list come
//   - parsing (OptionKeys::parse: text -> config, then settle),
//   - the rules, for a config given as text or built in code alike
//     (OptionKeys::settle: every key's rule in declaration order; a broken
//     rule is the one-line ConfigError "estimator: key = value: rule"),
//   - the options() that merges compare and results files store, with their
//     types (OptionKeys::list: every declared key, so none can be lost),
//   - the refusal of unknown keys, listing the known ones (OptionKeys::names).
// The common keys (region, cells, window, t0, slices, slice_width) are one
// such list, common_keys(); an OptionKeys<Config> of a config derived from
// CommonConfig starts with them.
#pragma once

#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

#include "granular/estimators/grid.hpp"
#include "granular/scene.hpp"

namespace granular::estimators {

template <typename Config>
class OptionKeys;

template <typename Config>
struct OptionKey {
  std::string key;
  OptionType type = OptionType::kString;
  // Parses `text` (the key was given) into `config`: the type's syntax and
  // arity only. Throws ConfigError naming the estimator, the key and the text.
  std::function<void(std::string_view estimator, const std::string& key, const std::string& text, Config& config)> read;
  // The key's rule on a config (given as text or in code): may fill a default
  // that depends on the scene or on keys declared before it; returns the rule
  // broken ("must be > 0 (length)") or "" when the value is fine. May be empty.
  std::function<std::string(const Scene& scene, Config& config)> settle;
  // The value that reads back to exactly `config`'s (%.17g numbers).
  std::function<std::string(const Config& config)> write;
};

// The keys every estimator takes, in the order they are read and settled.
const OptionKeys<CommonConfig>& common_keys();

// The common keys as keys of a config derived from CommonConfig.
template <typename Config>
OptionKey<Config> lift(const OptionKey<CommonConfig>& k) {
  OptionKey<Config> out{k.key, k.type, nullptr, nullptr, nullptr};
  out.read = [r = k.read](std::string_view e, const std::string& key, const std::string& t, Config& c) {
    r(e, key, t, static_cast<CommonConfig&>(c));
  };
  if (k.settle) {
    out.settle = [s = k.settle](const Scene& scene, Config& c) { return s(scene, static_cast<CommonConfig&>(c)); };
  }
  out.write = [w = k.write](const Config& c) { return w(static_cast<const CommonConfig&>(c)); };
  return out;
}

template <typename Config>
class OptionKeys {
 public:
  // `keys` are the config's own; a config derived from CommonConfig gets the
  // common keys first.
  explicit OptionKeys(std::vector<OptionKey<Config>> keys) {
    if constexpr (!std::is_same_v<Config, CommonConfig>) {
      static_assert(std::is_base_of_v<CommonConfig, Config>, "an estimator's config derives from CommonConfig");
      for (const OptionKey<CommonConfig>& k : common_keys().keys()) keys_.push_back(lift<Config>(k));
    }
    for (OptionKey<Config>& k : keys) keys_.push_back(std::move(k));
  }

  // Reads every declared key found in `options` into `config` (removing it);
  // absent keys keep config's values. No rule is checked (settle does).
  void read(std::string_view estimator, Options& options, Config& config) const {
    for (const OptionKey<Config>& k : keys_) {
      if (auto it = options.find(k.key); it != options.end()) {
        k.read(estimator, k.key, it->second, config);
        options.erase(it);
      }
    }
  }
  // Every key's rule, in declaration order (scene-dependent defaults filled).
  // Throws ConfigError "estimator: key = value: rule". Settling a settled
  // config changes nothing.
  void settle(std::string_view estimator, const Scene& scene, Config& config) const {
    for (const OptionKey<Config>& k : keys_) {
      if (!k.settle) continue;
      const std::string rule = k.settle(scene, config);
      if (!rule.empty()) refuse_option(estimator, k.key, k.write(config), rule);
    }
  }
  // Text -> config: `defaults` with every key of `options` read, unknown keys
  // refused (the message lists names()), then settled.
  Config parse(std::string_view estimator, const Scene& scene, const Options& options, Config defaults = {}) const {
    Options o = options;
    read(estimator, o, defaults);
    refuse_unknown_keys(estimator, o, names());
    settle(estimator, scene, defaults);
    return defaults;
  }
  // Every key's value and declared type.
  OptionList list(const Config& config) const {
    OptionList out;
    for (const OptionKey<Config>& k : keys_) {
      out.values[k.key] = k.write(config);
      out.types[k.key] = k.type;
    }
    return out;
  }
  std::vector<std::string> names() const {
    std::vector<std::string> n;
    for (const OptionKey<Config>& k : keys_) n.push_back(k.key);
    return n;
  }
  const std::vector<OptionKey<Config>>& keys() const { return keys_; }

 private:
  std::vector<OptionKey<Config>> keys_;
};

// `config` with every key's rule checked and its defaults filled.
template <typename Config>
Config settled(const OptionKeys<Config>& keys, std::string_view estimator, const Scene& scene, Config config) {
  keys.settle(estimator, scene, config);
  return config;
}

// "" when every key's rule holds for `config`, else the message of the
// ConfigError that settling it (and so building the estimator) would throw.
template <typename Config>
std::string rule_violation(const OptionKeys<Config>& keys, std::string_view estimator, const Scene& scene,
                           Config config) {
  try {
    keys.settle(estimator, scene, config);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return {};
}

// --- keys of the common shapes -------------------------------------------------

// A float; `ok` is the key's rule, `rule` its text ("must be > 0 (length)").
template <typename Config>
OptionKey<Config> number_key(std::string key, double Config::*field, bool (*ok)(double), std::string rule) {
  return {std::move(key), OptionType::kFloat,
          [field](std::string_view est, const std::string& k, const std::string& text, Config& c) {
            c.*field = parse_number(est, k, text);
          },
          [field, ok, rule](const Scene&, Config& c) { return ok(c.*field) ? std::string() : rule; },
          [field](const Config& c) { return format_number(c.*field); }};
}

// An integer in [lo, hi]; `rule` is its text.
template <typename Config, typename Int>
OptionKey<Config> integer_key(std::string key, Int Config::*field, std::int64_t lo, std::int64_t hi, std::string rule) {
  return {std::move(key), OptionType::kInteger,
          [field](std::string_view est, const std::string& k, const std::string& text, Config& c) {
            const std::int64_t v = parse_integer(est, k, text);
            if (v < std::int64_t(std::numeric_limits<Int>::min()) || v > std::int64_t(std::numeric_limits<Int>::max()))
              refuse_option(est, k, text, "out of range");
            c.*field = static_cast<Int>(v);
          },
          [field, lo, hi, rule](const Scene&, Config& c) {
            const auto v = std::int64_t(c.*field);
            return v >= lo && v <= hi ? std::string() : rule;
          },
          [field](const Config& c) { return std::to_string(c.*field); }};
}

// A point "x,y" inside the scene's domain [-W/2, W/2] x [0, H] (the default
// is checked too).
template <typename Config>
OptionKey<Config> point_key(std::string key, double Config::*x, double Config::*y) {
  return {std::move(key), OptionType::kFloatList,
          [x, y](std::string_view est, const std::string& k, const std::string& text, Config& c) {
            const std::vector<double> v = parse_numbers(est, k, text);
            if (v.size() != 2) refuse_option(est, k, text, "must be two numbers x0,y0 (length)");
            c.*x = v[0];
            c.*y = v[1];
          },
          [x, y](const Scene& scene, Config& c) { return domain_rule(scene, c.*x, c.*y); },
          [x, y](const Config& c) { return format_number(c.*x) + "," + format_number(c.*y); }};
}

inline bool positive(double v) { return v > 0.0; }
inline bool non_negative(double v) { return v >= 0.0; }

}  // namespace granular::estimators
