// Plug-in loading (plugin.hpp): dlopen, and the registry's record of what
// each library registered.
#include "granular/estimators/plugin.hpp"

#include <dlfcn.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <mutex>
#include <system_error>

#include "granular/estimators/estimator.hpp"
#include "registry_detail.hpp"

namespace granular::estimators {
namespace {

namespace fs = std::filesystem;

std::mutex& plugins_mutex() {
  static std::mutex m;
  return m;
}

std::vector<Plugin>& plugins() {
  static std::vector<Plugin> list;
  return list;
}

}  // namespace

Plugin load_plugin(const std::string& path) {
  std::error_code ec;
  if (path.empty()) throw PluginError("--plugin: an empty file name");
  if (!fs::exists(path, ec)) throw PluginError(path + ": no such plug-in file");
  if (fs::is_directory(path, ec)) throw PluginError(path + ": is a directory, not a plug-in library (.so)");
  const fs::path canonical = fs::canonical(path, ec);
  if (ec) throw PluginError(path + ": " + ec.message());
  const std::string where = canonical.string();

  std::lock_guard<std::mutex> lock(plugins_mutex());
  for (const Plugin& p : plugins()) {
    if (p.path == where) return p;
  }
  const std::vector<RegistryEntry> before = registered_estimators();
  // Registrations run inside dlopen; a name taken twice is collected (throwing
  // through the loader would leave it locked) and reported below.
  detail::begin_plugin_registration();
  void* handle = dlopen(where.c_str(), RTLD_NOW | RTLD_LOCAL);
  const std::vector<std::string> refused = detail::end_plugin_registration();
  if (handle == nullptr) {
    const char* why = dlerror();
    throw PluginError(path +
                      ": cannot load the plug-in: " + std::string(why != nullptr ? why : "unknown loader error"));
  }
  if (!refused.empty()) {
    std::string names;
    for (const std::string& n : refused) names += (names.empty() ? "" : ", ") + n;
    throw PluginError(path + ": registers estimator " + names +
                      ", a name already registered (by the library or a plug-in loaded before it)");
  }
  Plugin p;
  p.path = where;
  for (const RegistryEntry& e : registered_estimators()) {
    const bool old =
        std::any_of(before.begin(), before.end(), [&](const RegistryEntry& b) { return b.name == e.name; });
    if (!old) p.estimators.push_back(e.name);
  }
  if (p.estimators.empty()) {
    // Kept loaded: unloading code whose static initialisers ran is not safe.
    throw PluginError(path +
                      ": registers no estimator (a plug-in registers with GRANULAR_REGISTER_ESTIMATOR and links "
                      "granular::estimators)");
  }
  plugins().push_back(p);
  return p;
}

std::vector<std::string> plugin_search_path_files(const std::string& search_path, const std::string& what) {
  std::vector<std::string> files;
  std::size_t start = 0;
  while (start <= search_path.size()) {
    std::size_t end = search_path.find(':', start);
    if (end == std::string::npos) end = search_path.size();
    const std::string entry = search_path.substr(start, end - start);
    start = end + 1;
    if (entry.empty()) continue;
    std::error_code ec;
    if (fs::is_directory(entry, ec)) {
      std::vector<std::string> here;
      for (fs::directory_iterator it(entry, ec), stop; !ec && it != stop; it.increment(ec)) {
        const fs::path& f = it->path();
        if (f.extension() == ".so" && !fs::is_directory(f)) here.push_back(f.string());
      }
      if (ec) throw PluginError(what + " = " + search_path + ": " + entry + ": " + ec.message());
      std::sort(here.begin(), here.end());
      files.insert(files.end(), here.begin(), here.end());
    } else if (fs::exists(entry, ec)) {
      files.push_back(entry);
    } else {
      throw PluginError(what + " = " + search_path + ": " + entry + ": no such file or directory");
    }
  }
  return files;
}

std::vector<Plugin> load_plugins(const std::vector<std::string>& paths) {
  std::vector<std::string> all;
  if (const char* env = std::getenv(kPluginPathVariable); env != nullptr) {
    all = plugin_search_path_files(env, kPluginPathVariable);
  }
  all.insert(all.end(), paths.begin(), paths.end());
  std::vector<Plugin> out;
  for (const std::string& p : all) out.push_back(load_plugin(p));
  return out;
}

std::vector<Plugin> loaded_plugins() {
  std::lock_guard<std::mutex> lock(plugins_mutex());
  return plugins();
}

}  // namespace granular::estimators
