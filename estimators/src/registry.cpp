// The table of estimators by name. Each estimator's .cpp adds itself with
// GRANULAR_REGISTER_ESTIMATOR (a static initialiser: the library is shared, so
// every registration runs when it is loaded); tools look names up here.
#include <algorithm>
#include <mutex>
#include <stdexcept>

#include "granular/estimators/estimator.hpp"
#include "registry_detail.hpp"

namespace granular::estimators {
namespace {

std::vector<RegistryEntry>& table() {
  static std::vector<RegistryEntry> entries;
  return entries;
}

std::mutex& table_mutex() {
  static std::mutex m;
  return m;
}

// While a plug-in loads: the names it tried to register twice.
bool g_loading_plugin = false;
std::vector<std::string>& refused_names() {
  static std::vector<std::string> names;
  return names;
}

std::string known_names() {
  std::string s;
  for (const RegistryEntry& e : registered_estimators()) {
    if (!s.empty()) s += ", ";
    s += e.name;
  }
  return s;
}

// Appended to "no estimator named X (known: ...": where the others come from.
constexpr const char* kPluginHint = "; an estimator of a plug-in needs --plugin FILE.so or GRANULAR_PLUGIN_PATH";

}  // namespace

bool register_estimator(std::string name, std::string description, Factory make) {
  std::lock_guard<std::mutex> lock(table_mutex());
  for (const RegistryEntry& e : table()) {
    if (e.name != name) continue;
    if (g_loading_plugin) {
      refused_names().push_back(std::move(name));
      return false;
    }
    throw std::logic_error("estimator " + name + " registered twice");
  }
  table().push_back({std::move(name), std::move(description), make});
  return true;
}

namespace detail {

void begin_plugin_registration() {
  std::lock_guard<std::mutex> lock(table_mutex());
  g_loading_plugin = true;
  refused_names().clear();
}

std::vector<std::string> end_plugin_registration() {
  std::lock_guard<std::mutex> lock(table_mutex());
  g_loading_plugin = false;
  std::vector<std::string> out;
  out.swap(refused_names());
  return out;
}

}  // namespace detail

std::vector<RegistryEntry> registered_estimators() {
  std::vector<RegistryEntry> copy;
  {
    std::lock_guard<std::mutex> lock(table_mutex());
    copy = table();
  }
  std::sort(copy.begin(), copy.end(), [](const RegistryEntry& a, const RegistryEntry& b) { return a.name < b.name; });
  return copy;
}

std::unique_ptr<Estimator> make_estimator(std::string_view name, const Scene& scene, const Options& options) {
  for (const RegistryEntry& e : registered_estimators()) {
    if (e.name == name) return e.make(scene, options_for(name, options));
  }
  throw ConfigError("no estimator named " + std::string(name) + " (known: " + known_names() + kPluginHint + ")");
}

std::vector<std::string> parse_estimator_list(std::string_view list) {
  std::vector<std::string> names;
  std::string cur;
  const auto flush = [&] {
    if (cur.empty()) return;
    bool known = false;
    for (const RegistryEntry& e : registered_estimators()) known = known || e.name == cur;
    if (!known) throw ConfigError("no estimator named " + cur + " (known: " + known_names() + kPluginHint + ")");
    if (std::find(names.begin(), names.end(), cur) != names.end()) {
      throw ConfigError("estimator " + cur + " named twice");
    }
    names.push_back(cur);
    cur.clear();
  };
  for (char c : list) {
    if (c == ',' || c == ' ') {
      flush();
    } else {
      cur += c;
    }
  }
  flush();
  if (names.empty()) throw ConfigError("no estimators named (known: " + known_names() + ")");
  return names;
}

}  // namespace granular::estimators
